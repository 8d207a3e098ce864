"""The EPS model parameters the estimator needs: the schema of `config/eps.toml` and of the params
files that `epsrig fit` writes (one schema, so a fitted file is a valid `--params`)."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, model_validator

from epsrig.config import Q, Section, load_toml


class Mechanics(Section):
    i_APA: Q("rad/m", gt=0) = 2400.0
    i_pi: Q("rad/m", gt=0) = 125.0
    J_1m: Q("kg m^2", gt=0) = 1.32e-4
    x_r_max: Q("m", gt=0, le=0.5) = 0.075


class StaticFriction(Section):
    """Linear approximation of the 2Q static friction map, paper eq. (3) and Table 2."""

    k0_pos: Q("Nm", ge=0) = 0.056
    k0_neg: Q("Nm", ge=0) = 0.1258
    kw_pos: Q("Nms/rad", ge=0) = 4.195e-4
    kw_neg: Q("Nms/rad", ge=0) = 6.658e-5
    kr_pos: Q("Nm/N", ge=0) = 4.993e-5
    kr_neg: Q("Nm/N", ge=0) = 4.345e-5


class LuGre(Section):
    """Dynamic LuGre parameters, paper eq. (2) and Table 2."""

    sigma0: Q("Nm/rad", gt=0) = 4.5
    sigma1_0: Q("Nms/rad", ge=0) = 0.075
    omega_sigma1: Q("rad/s", gt=0) = 0.75
    sigma2: Q("Nms/rad", ge=0) = 0.0


class FrictionMap(Section):
    """Measured 2Q static friction map (paper Fig. 4): T_fs at |omega_rot| x |F_r| grid points.

    `T_pos[i][j]` is the friction level for omega_rot >= 0 at speed `omega[i]`, load `F[j]`;
    `T_neg` likewise for omega_rot < 0 (both positive magnitudes). `spread` and `count` have the
    same shape per direction when known (standard deviation and sample count of each cell).
    """

    omega: list[float] = Field(min_length=1)
    F: list[float] = Field(min_length=1)
    T_pos: list[list[float]]
    T_neg: list[list[float]]
    spread_pos: list[list[float]] | None = None
    spread_neg: list[list[float]] | None = None
    count_pos: list[list[int]] | None = None
    count_neg: list[list[int]] | None = None

    @model_validator(mode="after")
    def _shapes(self):
        n, m = len(self.omega), len(self.F)
        for name in ("T_pos", "T_neg", "spread_pos", "spread_neg", "count_pos", "count_neg"):
            tab = getattr(self, name)
            if tab is not None and (len(tab) != n or any(len(r) != m for r in tab)):
                raise ValueError(f"{name} must be {n} rows (omega) x {m} columns (F)")
        return self


class EffectEntry(Section):
    """A model effect added to the baseline (issue 7): its library name and fitted parameters."""

    name: str
    params: dict[str, float] = {}
    file: str | None = None  # user-defined effect file, when not built in


class EpsParams(Section):
    mechanics: Mechanics = Mechanics()
    friction: StaticFriction = StaticFriction()
    lugre: LuGre = LuGre()
    friction_map: FrictionMap | None = None
    effects: list[EffectEntry] = []
    # free-form provenance written by `epsrig fit` (source logs, ci95, rmse, ...)
    fit: dict = {}


def load_params(path: Path | str, overrides: list[str] | None = None) -> EpsParams:
    """Load and validate a params file (config/eps.toml or one written by `epsrig fit`)."""
    return load_toml(path, EpsParams, overrides)
