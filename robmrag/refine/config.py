"""The ``refine`` section of ``params.yaml``: 3D-aware pose refinement settings."""

from __future__ import annotations

from dataclasses import dataclass

from robmrag.errors import ConfigError

#: Candidate camera offsets ``(d_azimuth, d_elevation)`` in rad, smallest first. The first six
#: are the released code's K = 6 (azimuth +-0.3 and +-0.6, elevation +-0.3); the K sweep takes
#: the first K.
DEFAULT_OFFSET_LIST: tuple[tuple[float, float], ...] = (
    (-0.3, 0.0), (0.3, 0.0), (0.0, -0.3), (0.0, 0.3), (-0.6, 0.0), (0.6, 0.0),
    (-0.15, 0.0), (0.15, 0.0), (0.0, -0.15), (0.0, 0.15),
)


@dataclass(frozen=True)
class RefineConfig:
    """3D-aware pose refinement (the paper's section; PROTOCOL 5.4 for the released variant).

    Attributes:
        k: Number of rotated views rendered (0 = no refinement). The first ``k`` of ``offsets``.
        offsets: Candidate ``[d_azimuth, d_elevation]`` camera offsets in rad about the object.
        stride: Lift one Gaussian per ``stride x stride`` pixel block of the reference.
        backend: ``auto`` (CUDA gsplat when present), ``cpu`` (gsplat's torch reference
            functions + the project's compositor) or ``cuda``.
        centre: Rotation centre: ``origin`` (the cameras' look-at point, as the released
            re-render orbits) or ``gaussians`` (the lifted points' bounding-box centre).
    """

    k: int = 6
    offsets: tuple[tuple[float, float], ...] = DEFAULT_OFFSET_LIST
    stride: int = 2
    backend: str = "auto"
    centre: str = "origin"

    def __post_init__(self) -> None:
        if not isinstance(self.k, int) or not 0 <= self.k <= len(self.offsets):
            raise ConfigError("refine.k", f"an integer in [0, {len(self.offsets)}] "
                              "(the number of offsets listed)", got=self.k)
        for i, o in enumerate(self.offsets):
            if len(o) != 2 or any(abs(float(x)) > 1.5 for x in o):
                raise ConfigError(f"refine.offsets[{i}]", "[d_azimuth, d_elevation] in rad, "
                                  "|x| <= 1.5", got=o)
        if self.stride < 1:
            raise ConfigError("refine.stride", "an integer >= 1", got=self.stride)
        if self.backend not in ("auto", "cpu", "cuda"):
            raise ConfigError("refine.backend", "'auto', 'cpu' or 'cuda'", got=self.backend)
        if self.centre not in ("origin", "gaussians"):
            raise ConfigError("refine.centre", "'origin' or 'gaussians'", got=self.centre)

    def active_offsets(self, k: int | None = None) -> list[tuple[float, float]]:
        """The first ``k`` (default ``self.k``) offsets."""
        k = self.k if k is None else k
        return [tuple(map(float, o)) for o in self.offsets[:k]]  # type: ignore[misc]
