"""What the samplers see of a batch of shading points, and what they give back."""
from __future__ import annotations

import dataclasses

import numpy as np

from . import brdf


@dataclasses.dataclass
class ShadingPoints:
    """A batch of n surface points seen by camera samples; arrays are (n, ...)."""
    position: np.ndarray   # (n, 3) float64
    ng: np.ndarray         # (n, 3) geometric normal, on the side of wo
    ns: np.ndarray         # (n, 3) shading normal, on the side of wo
    wo: np.ndarray         # (n, 3) toward the camera
    params: "brdf.SurfaceParams"   # arrays shaped (n, 1, ...) so they broadcast over samples
    pixel_index: np.ndarray  # (n,) which pixel of the tile-pass each point belongs to
    _bsdf: object = None
    _last_eval: tuple = ()
    # per-batch tables of techniques (e.g. the pixel sampler's cell probabilities): kept
    # here, never on the technique, because one strategy serves every tile thread
    scratch: dict = dataclasses.field(default_factory=dict)
    # (n,) for each point, the point of the batch whose per-point tables (the regions'
    # weights) it samples with, e.g. the first sample of its pixel; None: its own
    table_of: np.ndarray | None = None
    # (n, 3) the smooth normals before a normal map bent ns, or None (not bent)
    unbent: np.ndarray | None = None

    def __len__(self) -> int:
        return self.position.shape[0]

    def subset(self, index: np.ndarray) -> "ShadingPoints":
        """The points `index` (int array) as a batch of their own."""
        return ShadingPoints(self.position[index], self.ng[index], self.ns[index],
                             self.wo[index], self.params.take(index), self.pixel_index[index],
                             unbent=None if self.unbent is None else self.unbent[index])

    @property
    def bsdf(self):
        """The prepared BSDF of every point, shaped to broadcast over a sample axis."""
        if self._bsdf is None:
            unbent = None if self.unbent is None else self.unbent[:, None, :]
            self._bsdf = brdf.prepare(self.params, self.ns[:, None, :], self.wo[:, None, :],
                                      unbent)
        return self._bsdf

    def eval_pdf(self, wi: np.ndarray):
        """f*cos (n, k, 3) and BSDF pdf (n, k) for directions wi (n, k, 3).

        The last result is kept: the estimator asks for f and, for MIS, the BSDF pdf of
        the same directions, and one evaluation serves both."""
        if not (self._last_eval and self._last_eval[0] is wi):
            self._last_eval = (wi, brdf.eval_pdf_prepared(self.bsdf, wi))
        return self._last_eval[1]


@dataclasses.dataclass
class DirectionSamples:
    wi: np.ndarray    # (n, k, 3)
    pdf: np.ndarray   # (n, k) density of the technique that drew them
    value: np.ndarray | None = None  # (n, k, 3) bsdf_eval(wi) when the technique knows it
