"""Reading a Blender node tree's links: what feeds a socket, what feeds an output."""
from __future__ import annotations


def follow(socket):
    """(node, output socket) linked into an input socket, through reroutes; None if unlinked."""
    seen = 0
    while socket.is_linked and seen < 100:
        link = socket.links[0]
        if link.is_muted or not link.is_valid:
            return None
        node = link.from_node
        if node.type == "REROUTE":
            socket, seen = node.inputs[0], seen + 1
            continue
        return node, link.from_socket
    return None


def surface_node(tree):
    """The shader node feeding the active Cycles output's Surface, or (None, reason)."""
    out = tree.get_output_node("CYCLES")
    if out is None:
        return None, "has no active output node for Cycles"
    src = follow(out.inputs["Surface"])
    if src is None:
        return None, "has nothing connected to its output's Surface"
    return src[0], None
