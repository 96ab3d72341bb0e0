"""Rewrite the settings table of README.md from core/settings.py's declarations.

Run after adding or changing a setting; tests/test_settings_schema.py fails until the
README matches."""
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
START, END = "<!-- settings-table -->", "<!-- /settings-table -->"


def main() -> int:
    from tessera.core.settings import markdown_table
    readme = ROOT / "README.md"
    text = readme.read_text(encoding="utf-8")
    if START not in text or END not in text:
        print(f"README.md has no {START} ... {END} section", file=sys.stderr)
        return 1
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(f"{head}{START}\n{markdown_table()}\n{END}{tail}", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
