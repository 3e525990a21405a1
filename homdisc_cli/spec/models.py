"""The YAML spec (docs/spec.md) as pydantic v2 models (no I/O; the loader is
:mod:`homdisc_cli.spec.config`).

Every model forbids unknown keys, so a typo is an error, and every error names
the offending field (a :class:`~homdisc_cli.errors.FieldError` that the loader turns into
``<file>: <field path>: <reason>``, one line).

Checked at validation: shapes, finiteness, ρ > 0, h > 0, μ ≠ 0 and μ ∈ [−1, 1/ñ],
controllability of (A, B) (and of every block (A_i, B_i) when ``blocks`` is
given), the block structure of A and B, length of x0, design X/Y shapes,
noise fields per kind. Checks that depend on the scheme (nilpotency,
Assumption 1) are left to the numeric core.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    field_validator,
    model_validator,
)

from ..certificate.driver import DEFAULTS as CERTIFY_DEFAULTS
from ..core import constants as _C
from ..core.blockform import (
    block_controllability_violation,
    block_form_hint,
    block_form_violation,
    block_slices,
)
from ..core.constants import B_RANGE
from ..core.homogeneity import mu_violation, rho_violation
from ..core.linalg import controllability_index as _controllability_index
from ..core.text import num
from ..errors import FieldError, SpecError
from ..registry import DESIGN_METHODS as METHODS
from ..registry import NOISE_KINDS, NORMALIZATIONS, OBJECTIVES, SCHEMES, X0_SET_KINDS
from ..simulation.montecarlo import MAX_RUNS
from ..tune.search import DEFAULT_BUDGET

__all__ = [
    "SCHEMES",
    "OBJECTIVES",
    "NORMALIZATIONS",
    "NOISE_KINDS",
    "Spec",
    "DesignSpec",
    "BlockDesign",
    "SimulationSpec",
    "X0SetSpec",
    "NoiseSignal",
    "NoiseSpec",
    "CertifySpec",
    "TuneSpec",
    "METHODS",
    "controllability_index",
    "SYM_RTOL",
    "MAX_NAME_CHARS",
]


#: largest accepted ``tune.max_evaluations``
MAX_TUNE_EVALUATIONS = 100_000

#: relative tolerance of the symmetry test of a user-given X
SYM_RTOL = _C.SYM_RTOL

Matrix = list[list[float]]


def _cfg(**extra: Any) -> ConfigDict:
    return ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, **extra)


# ----------------------------------------------------------------------------
# small validation helpers (pure numpy)


def _shape_of(rows: Matrix, field: str) -> tuple[int, int]:
    if len(rows) == 0:
        raise FieldError(field, "must be a non-empty matrix (list of rows)")
    lengths = {len(r) for r in rows}
    if len(lengths) != 1:
        raise FieldError(field, f"rows have different lengths {sorted(lengths)}")
    (ncols,) = lengths
    if ncols == 0:
        raise FieldError(field, "rows must be non-empty")
    return len(rows), ncols


def _shape_str(shape: tuple[int, int]) -> str:
    return f"{shape[0]}×{shape[1]}"


def controllability_index(A: np.ndarray, B: np.ndarray) -> tuple[int | None, int]:
    """(ñ, rank) of :func:`homdisc_cli.core.linalg.controllability_index`, overflow as a field
    error.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)

    Returns
    -------
    tuple of (int or None, int)
        The controllability index ñ (None when not controllable) and the rank of
        [B, AB, ...].

    Raises
    ------
    FieldError
        ``A, B`` when the powers of A overflow.
    """
    try:
        return _controllability_index(A, B)
    except OverflowError as exc:
        raise FieldError("A, B", str(exc)) from None


# ----------------------------------------------------------------------------
# models


class BlockDesign(BaseModel):
    """Given X, Y for one block (multi-input); omit both to solve the SDP."""

    model_config = _cfg()

    X: Matrix | None = Field(None, description="n_i×n_i symmetric positive definite")
    Y: Matrix | None = Field(None, description="1×n_i (B_i is a column)")

    @field_validator("Y", mode="before")
    @classmethod
    def _flat_y(cls, v: Any) -> Any:
        return _row_if_flat(v)

    @model_validator(mode="after")
    def _pair(self) -> BlockDesign:
        _check_xy_pair(self.X, self.Y)
        return self


def _row_if_flat(v: Any) -> Any:
    """A flat list of numbers for Y (single input) means one row."""
    if isinstance(v, list) and v and all(_is_number(e) for e in v):
        return [v]
    return v


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_xy_pair(X: Matrix | None, Y: Matrix | None) -> None:
    if (X is None) != (Y is None):
        missing = "Y" if Y is None else "X"
        raise FieldError(missing, "X and Y must be given together (or neither, to solve the SDP)")
    if X is not None:
        r, c = _shape_of(X, "X")
        if r != c:
            raise FieldError("X", f"must be square, got {_shape_str((r, c))}")
        _shape_of(Y, "Y")
        Xa = np.asarray(X, dtype=float)
        scale = max(float(np.max(np.abs(Xa))), _C.SCALE_FLOOR)
        if float(np.max(np.abs(Xa - Xa.T))) > SYM_RTOL * scale:
            raise FieldError("X", "must be symmetric")
        w = np.linalg.eigvalsh(0.5 * (Xa + Xa.T))
        if w[0] <= 0:
            raise FieldError("X", f"must be positive definite (smallest eigenvalue {num(w[0])})")


class DesignSpec(BaseModel):
    """How to obtain X, Y (Theorem 3, docs/theory.md, section 3)."""

    model_config = _cfg()

    method: Literal[METHODS] = Field(  # type: ignore[valid-type]
        "sdp",
        description="how X, Y are found when not given: sdp (the LMI (10) solved with "
        "cvxpy, default) or block (closed-form block construction, no solver)",
    )
    objective: Literal[OBJECTIVES] | None = Field(  # type: ignore[valid-type]
        None,
        description="SDP objective (max_margin | min_cond | feasibility); default: the design "
        "core's default (max_margin); ignored when X, Y are given",
    )
    normalization: Literal[NORMALIZATIONS] = Field(  # type: ignore[valid-type]
        "x11",
        description="scale of the homogeneous LMI solution: x11 (X[0][0] = 1, default), "
        "trace (trace X = n), none (solver's scale)",
    )
    X: Matrix | None = Field(None, description="single input: given X (n×n, X = Xᵀ ≻ 0)")
    Y: Matrix | None = Field(None, description="single input: given Y (1×n)")
    blocks_override: list[BlockDesign | None] | None = Field(
        None,
        description="multi-input: one entry per block, {X, Y} or null (null/{} = SDP)",
    )

    @field_validator("Y", mode="before")
    @classmethod
    def _flat_y(cls, v: Any) -> Any:
        return _row_if_flat(v)

    @model_validator(mode="after")
    def _pair(self) -> DesignSpec:
        _check_xy_pair(self.X, self.Y)
        return self


class X0SetSpec(BaseModel):
    """Initial states of a Monte Carlo study (``homdisc simulate --runs N``): run 0 starts
    at ``x0``, runs 1..N−1 are drawn from this set."""

    model_config = _cfg()

    kind: Literal[X0_SET_KINDS] = Field(  # type: ignore[valid-type]
        ..., description="box: uniform in [lo, hi] componentwise; ball: ‖x0‖_d uniform in "
        "(0, radius] with a uniform direction on the unit sphere"
    )
    lo: list[float] | None = Field(None, description="box: lower corner, length n")
    hi: list[float] | None = Field(None, description="box: upper corner, length n")
    radius: float | None = Field(None, gt=0, description="ball: largest ‖x0‖_d")
    seed: int = Field(0, ge=0, description="seed of the draw")

    @model_validator(mode="after")
    def _fields(self) -> X0SetSpec:
        if self.kind == "box":
            if self.lo is None or self.hi is None or self.radius is not None:
                raise ValueError("kind box needs lo and hi (and no radius)")
            if any(not (a <= b) for a, b in zip(self.lo, self.hi, strict=False)):
                raise ValueError("lo must be <= hi componentwise")
            if not all(np.isfinite(self.lo + self.hi)):
                raise ValueError("lo and hi must be finite")
        else:
            if self.radius is None or self.lo is not None or self.hi is not None:
                raise ValueError("kind ball needs radius (and no lo, hi)")
            if not np.isfinite(self.radius):
                raise ValueError("radius must be finite")
        return self


class SimulationSpec(BaseModel):
    model_config = _cfg()

    x0: list[float] = Field(..., description="initial state, length n")
    t_final: float = Field(..., gt=0, description="horizon (time units)")
    schemes: list[Literal[SCHEMES]] = Field(  # type: ignore[valid-type]
        list(SCHEMES), description=f"schemes to simulate, among {', '.join(SCHEMES)}"
    )
    settle_tol: float = Field(_C.SETTLE_TOL, gt=0, description="settling threshold on ‖x_k‖₂")
    divergence_bound: float = Field(_C.DIVERGENCE_BOUND, gt=0,
                                    description="‖x‖₂ above this = diverged")
    intersample: int = Field(
        0, ge=0, description="extra points recorded inside each sample (0 = samples only)"
    )
    runs: int = Field(
        1, ge=1, le=MAX_RUNS,
        description="number of Monte Carlo runs (1 = the single nominal run; see --runs)",
    )
    x0_set: X0SetSpec | None = Field(
        None, description="initial states of runs 1..N-1 (absent: all start at x0)"
    )

    @field_validator("schemes")
    @classmethod
    def _unique(cls, v: list[str]) -> list[str]:
        if not v:
            raise ValueError("must list at least one scheme")
        dup = sorted({s for s in v if v.count(s) > 1})
        if dup:
            raise ValueError(f"duplicate scheme(s) {', '.join(dup)}")
        return v


# per kind: required fields, optional fields (everything else is rejected)
_NOISE_FIELDS: dict[str, tuple[set[str], set[str]]] = {
    "none": (set(), {"amplitude", "frequency", "phase", "std", "clip", "seed"}),
    "uniform": ({"amplitude"}, {"seed"}),
    "sinusoid": ({"amplitude", "frequency"}, {"phase"}),
    "gaussian": ({"std"}, {"clip", "seed"}),
}


class NoiseSignal(BaseModel):
    """One noise signal (docs/theory.md, section 11), applied to every state component.

    - none: zero (other fields are ignored, so a signal can be switched off)
    - uniform: i.i.d. uniform in [−amplitude, amplitude] (per sample), seeded
    - sinusoid: amplitude·sin(frequency·t + phase), frequency in rad/s
    - gaussian: i.i.d. normal(0, std), clipped to [−clip, clip]
      (clip defaults to 3·std; see :attr:`clip_value`), seeded
    """

    model_config = _cfg()

    kind: Literal[NOISE_KINDS]  # type: ignore[valid-type]
    amplitude: float | None = Field(None, ge=0)
    frequency: float | None = Field(None, ge=0, description="rad/s")
    phase: float | None = Field(None, description="rad, default 0")
    std: float | None = Field(None, ge=0)
    clip: float | None = Field(None, gt=0, description="default 3·std")
    seed: int | None = Field(None, ge=0, description="default 0")
    channel: Literal["state", "input"] | Matrix = Field(
        "state",
        description="perturbation only: where q_p enters x' = Ax + Bu + E q_p: state "
        "(E = I, every state; default), input (E = B, matched), or an n×p matrix E",
    )

    @field_validator("channel", mode="before")
    @classmethod
    def _flat_channel(cls, v: Any) -> Any:
        if isinstance(v, list) and v and all(_is_number(e) for e in v):
            return [[e] for e in v]  # a flat list is one column, like B
        return v

    @model_validator(mode="after")
    def _per_kind(self) -> NoiseSignal:
        required, optional = _NOISE_FIELDS[self.kind]
        given = {f for f in ("amplitude", "frequency", "phase", "std", "clip", "seed")
                 if getattr(self, f) is not None}
        for f in sorted(required - given):
            raise FieldError(f, f"required for kind '{self.kind}'")
        for f in sorted(given - required - optional):
            raise FieldError(f, f"not used by kind '{self.kind}'")
        return self

    @property
    def clip_value(self) -> float | None:
        """Clip bound for gaussian noise (default 3·std), else None."""
        if self.kind != "gaussian":
            return None
        return self.clip if self.clip is not None else 3.0 * float(self.std or 0.0)

    @property
    def seed_value(self) -> int:
        return int(self.seed or 0)

    @property
    def phase_value(self) -> float:
        return float(self.phase or 0.0)


class NoiseSpec(BaseModel):
    model_config = _cfg()

    @model_validator(mode="after")
    def _channel_only_for_perturbation(self) -> NoiseSpec:
        if self.measurement is not None and self.measurement.channel != "state":
            raise FieldError(
                "measurement.channel", "only the perturbation has a channel (measurement "
                "noise is added to the sampled state)"
            )
        return self

    perturbation: NoiseSignal | None = Field(None, description="additive q_p(t) in x' = Ax+Bu+q_p")
    measurement: NoiseSignal | None = Field(None, description="q_m(t_k) added to the sampled x")


class CertifySpec(BaseModel):
    model_config = _cfg()

    delta_points: int = Field(CERTIFY_DEFAULTS["delta_points"], ge=2,
                              description="grid points on (0, r*] for δ")
    sphere_points: int = Field(CERTIFY_DEFAULTS["sphere_points"], ge=1,
                               description="samples of the unit P-sphere")
    k_max: int = Field(CERTIFY_DEFAULTS["k_max"], ge=1, description="largest k tried for k*")
    seed: int = Field(CERTIFY_DEFAULTS["seed"], ge=0, description="seed of the sphere samples")
    delta_min_fraction: float = Field(
        CERTIFY_DEFAULTS["delta_min_fraction"], gt=0, lt=1,
        description="smallest δ of the geometric grid, as a fraction of r*"
    )
    radius_range: list[float] | None = Field(
        None,
        description="[lo, hi]: the range of ‖x‖_d certified for a plant whose A is not "
        "nilpotent (default [1e-6, 1e6]·‖x0‖_d, or [1e-6, 1e6] without simulation.x0)",
    )

    @field_validator("radius_range")
    @classmethod
    def _radius_range(cls, v: list[float] | None) -> list[float] | None:
        if v is None:
            return v
        if len(v) != 2:
            raise ValueError(f"must be [lo, hi] (two numbers), got {len(v)} values")
        lo, hi = float(v[0]), float(v[1])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"must be finite, got [{num(lo)}, {num(hi)}]")
        if not 0 < lo < hi:
            raise ValueError(f"must have 0 < lo < hi, got [{num(lo)}, {num(hi)}]")
        return [lo, hi]


class TuneSpec(BaseModel):
    """``homdisc tune`` settings: ranges the search may move μ and ρ in (absent: keep the
    spec's value), the time and evaluation budgets and the seed."""

    model_config = _cfg()

    mu: list[float] | None = Field(
        None, description="[lo, hi]: μ may move in this range (same sign as the spec's μ)"
    )
    rho: list[float] | None = Field(None, description="[lo, hi]: ρ may move in this range")
    budget: float = Field(DEFAULT_BUDGET, gt=0, le=86400,
                          description="time budget in seconds (a deadline)")
    max_evaluations: int | None = Field(
        None, ge=1, le=MAX_TUNE_EVALUATIONS,
        description="at most this many objective evaluations per block (the result is then "
        "the same on any machine when this count stops the search)")
    seed: int = Field(0, ge=0, description="seed of the search's coarse sphere samples")

    @field_validator("mu", "rho")
    @classmethod
    def _range(cls, v: list[float] | None) -> list[float] | None:
        if v is None:
            return v
        if len(v) != 2:
            raise ValueError(f"must be [lo, hi] (two numbers), got {len(v)} values")
        if not v[0] <= v[1]:
            raise ValueError(f"must have lo <= hi, got [{num(v[0])}, {num(v[1])}]")
        return [float(v[0]), float(v[1])]


#: longest accepted ``name`` (it becomes a folder name and a report label)
MAX_NAME_CHARS = 200


class Spec(BaseModel):
    """A homdisc spec (docs/spec.md)."""

    model_config = _cfg()

    name: str | None = Field(None, description="label used in reports (default: file stem)")
    A: Matrix = Field(..., description="n×n")
    B: Matrix = Field(..., description="n×m; a flat list is a single column")
    mu: float | list[float] = Field(..., description="μ ∈ [−1, 1/ñ], μ ≠ 0; or one per block")
    rho: float | list[float] = Field(..., description="ρ > 0; or one per block")
    h: float = Field(..., gt=0, description="sampling period")
    blocks: list[int] | Literal["auto"] | None = Field(
        None, description="block sizes n_i (Assumption 2), or 'auto': homdisc finds x = T z "
        "with (T⁻¹AT, T⁻¹B) in block form and designs in z; everything else stays in x")
    design: DesignSpec = Field(default_factory=DesignSpec)
    simulation: SimulationSpec | None = Field(
        None, description="needed by simulate only (design and certify do without it)"
    )
    noise: NoiseSpec | None = None
    certify: CertifySpec = Field(default_factory=CertifySpec)
    tune: TuneSpec | None = Field(None, description="homdisc tune: search ranges and budget")

    _source: str = PrivateAttr("<spec>")

    @field_validator("name")
    @classmethod
    def _plain_name(cls, v: str | None) -> str | None:
        # the name reaches reports (junit.xml), folder names and the terminal
        if v is None:
            return v
        if len(v) > MAX_NAME_CHARS:
            raise ValueError(f"at most {MAX_NAME_CHARS} characters, got {len(v)}")
        bad = next((c for c in v if ord(c) < 32 or 127 <= ord(c) < 160), None)
        if bad is not None:
            raise ValueError(f"control character {bad!r} is not allowed in a name")
        return v
    _sha256: str | None = PrivateAttr(None)
    _overrides: list[str] = PrivateAttr(default_factory=list)
    _gains_file: str | None = PrivateAttr(None)
    _n_tilde: int | None = PrivateAttr(None)
    _transform: Any = PrivateAttr(None)

    # -- shape normalisation -------------------------------------------------

    @field_validator("B", mode="before")
    @classmethod
    def _flat_b(cls, v: Any) -> Any:
        if isinstance(v, list) and v and all(_is_number(e) for e in v):
            return [[e] for e in v]
        return v

    @field_validator("mu", "rho", mode="before")
    @classmethod
    def _number_or_list(cls, v: Any) -> Any:
        if _is_number(v):
            return v
        if isinstance(v, list):
            if not v:
                raise ValueError("empty list (give a number, or one number per block)")
            if all(_is_number(e) for e in v):
                return v
        raise ValueError("must be a number, or a list of numbers (one per block)")

    @field_validator("blocks")
    @classmethod
    def _pos_blocks(cls, v: list[int] | str | None) -> list[int] | str | None:
        if v is not None and v != "auto":
            if not v:
                raise ValueError("must be a non-empty list of block sizes")
            if any(k < 1 for k in v):
                raise ValueError(f"block sizes must be >= 1, got {v}")
        return v

    # -- cross-field checks --------------------------------------------------

    @model_validator(mode="after")
    def _check(self) -> Spec:
        n, nc = _shape_of(self.A, "A")
        if n != nc:
            raise FieldError("A", f"must be square, got {_shape_str((n, nc))}")
        nb, m = _shape_of(self.B, "B")
        if nb != n:
            raise FieldError(
                "B", f"must have n = {n} rows (A is {n}×{n}), got {_shape_str((nb, m))}"
            )

        A = np.asarray(self.A, dtype=float)
        B = np.asarray(self.B, dtype=float)
        nz = np.abs(B[B != 0])  # the input's scale: the gains are about 1/B
        if nz.size and not (B_RANGE[0] <= nz.min() and nz.max() <= B_RANGE[1]):
            raise FieldError(
                "B", f"nonzero entries range from {nz.min():.3g} to {nz.max():.3g}, outside "
                f"[{B_RANGE[0]:g}, {B_RANGE[1]:g}] where the gains (about 1/B) stay in double "
                "precision; rescale the input u"
            )
        n_tilde, rank = controllability_index(A, B)
        if n_tilde is None:
            raise FieldError(
                "A, B", f"pair is not controllable (rank of [B, AB, ...] is {rank} < {n})"
            )
        self._n_tilde = n_tilde

        blocks = self.blocks
        if blocks == "auto":
            blocks = None
            if m > 1:
                from ..core.blockform import find_block_form

                try:
                    self._transform = find_block_form(A, B)
                except SpecError as exc:
                    raise FieldError("blocks", f"auto: {exc}") from None
                blocks = list(self._transform.blocks)
                # the structure checks below run on the block coordinates z = T⁻¹x
                A, B = self._transform.Az, self._transform.Bz
        if blocks is None and m > 1:
            raise FieldError(
                "blocks",
                f"required for multi-input (B has m = {m} columns): give the block sizes n_i "
                "of Assumption 2, one single-input block per column of B, or `blocks: auto` "
                "(homdisc then finds the block coordinates itself)"
                + _block_form_hint(A, B, None),
            )
        if blocks is not None:
            if sum(blocks) != n:
                raise FieldError(
                    "blocks", f"sizes {blocks} sum to {sum(blocks)}, expected n = {n}"
                )
            if len(blocks) != m:
                raise FieldError(
                    "blocks",
                    f"{len(blocks)} blocks but B has m = {m} columns (one input per block)",
                )
        nblk = 1 if blocks is None else len(blocks)

        mus = self._per_block("mu", self.mu, nblk)
        rhos = self._per_block("rho", self.rho, nblk)
        for i, r in enumerate(rhos):
            reason = rho_violation(r)
            if reason:
                raise FieldError(self._idx("rho", i, nblk), reason)

        if blocks is None:
            bounds = [n_tilde]
        else:
            bounds = list(blocks)
            # A block upper triangular, B block diagonal (Assumption 2): the one check
            bad = block_form_violation(A, B, blocks)
            if bad is not None:
                raise FieldError(bad[0], bad[1] + _block_form_hint(A, B, blocks))
            reason = block_controllability_violation(A, B, blocks)
            if reason:
                raise FieldError("A, B", reason)
        for i, (mu, nt) in enumerate(zip(mus, bounds, strict=True)):
            f = self._idx("mu", i, nblk)
            which = "ñ" if blocks is None else f"n_{i + 1}"
            reason = mu_violation(mu, nt, which)
            if reason:
                raise FieldError(f, reason)

        if self.simulation is not None:
            self._check_simulation(n)
        if self.noise is not None and self.noise.perturbation is not None:
            self._check_channel(n, m)
        self._check_design(n, m, blocks)
        self._check_tune(mus, rhos, bounds)
        return self

    def _check_simulation(self, n: int) -> None:
        if len(self.simulation.x0) != n:
            raise FieldError(
                "simulation.x0", f"must have length n = {n}, got {len(self.simulation.x0)}"
            )
        xs = self.simulation.x0_set
        if xs is not None and xs.kind == "box":
            for f in ("lo", "hi"):
                if len(getattr(xs, f)) != n:
                    raise FieldError(f"simulation.x0_set.{f}",
                                     f"must have length n = {n}, got {len(getattr(xs, f))}")
        if xs is not None and xs.kind == "ball" and self.m > 1:
            raise FieldError("simulation.x0_set.kind",
                             "ball needs one homogeneous norm (a single-input plant); "
                             "use kind box")
        if self.simulation.t_final < self.h:
            raise FieldError(
                "simulation.t_final",
                f"must be at least one sampling period h = {num(self.h)}, "
                f"got {num(self.simulation.t_final)}",
            )

    def _check_channel(self, n: int, m: int) -> None:
        ch = self.noise.perturbation.channel
        if isinstance(ch, list):
            r, _ = _shape_of(ch, "noise.perturbation.channel")
            if r != n:
                raise FieldError(
                    "noise.perturbation.channel",
                    f"a matrix must have n = {n} rows (the perturbation enters "
                    f"x' = Ax + Bu + Eq), got {r}",
                )

    def _check_tune(self, mus: list[float], rhos: list[float], bounds: list[int]) -> None:
        t = self.tune
        if t is None:
            return
        if t.mu is not None:
            lo, hi = t.mu
            for i, (mu, nt) in enumerate(zip(mus, bounds, strict=True)):
                if lo <= 0 <= hi:
                    raise FieldError("tune.mu", f"must not contain 0 (got [{num(lo)}, "
                                      f"{num(hi)}]; finite-time needs mu < 0, nearly "
                                      "fixed-time mu > 0)")
                if not lo <= mu <= hi:
                    raise FieldError("tune.mu", f"must contain the spec's mu = {num(mu)}"
                                      f"{f' (block {i + 1})' if len(mus) > 1 else ''}, got "
                                      f"[{num(lo)}, {num(hi)}]")
                if lo < -1.0 or hi > 1.0 / nt:
                    raise FieldError("tune.mu", f"must lie in [-1, {num(1.0 / nt)}], got "
                                      f"[{num(lo)}, {num(hi)}]")
        if t.rho is not None:
            lo, hi = t.rho
            if not lo > 0:
                raise FieldError("tune.rho", f"must be > 0, got [{num(lo)}, {num(hi)}]")
            for i, r in enumerate(rhos):
                if not lo <= r <= hi:
                    raise FieldError("tune.rho", f"must contain the spec's rho = {num(r)}"
                                      f"{f' (block {i + 1})' if len(rhos) > 1 else ''}, got "
                                      f"[{num(lo)}, {num(hi)}]")

    @staticmethod
    def _idx(field: str, i: int, nblk: int) -> str:
        return f"{field}[{i}]" if nblk > 1 else field

    def _per_block(self, field: str, v: float | list[float], nblk: int) -> list[float]:
        if isinstance(v, list):
            if self.blocks is None and len(v) != 1:
                raise FieldError(
                    field, f"a list of {len(v)} values needs `blocks` (one per block)"
                )
            if len(v) != nblk:
                raise FieldError(
                    field, f"expected {nblk} values (one per block), got {len(v)}"
                )
            return [float(e) for e in v]
        return [float(v)] * nblk

    def _check_design(self, n: int, m: int, blocks: list[int] | None) -> None:
        d = self.design
        multi = blocks is not None and len(blocks) > 1
        if multi:
            if d.X is not None:
                raise FieldError(
                    "design.X", "multi-input spec: give X, Y per block under design.blocks_override"
                )
            if d.blocks_override is not None:
                if len(d.blocks_override) != len(blocks):
                    raise FieldError(
                        "design.blocks_override",
                        f"expected {len(blocks)} entries (one per block), "
                        f"got {len(d.blocks_override)}",
                    )
                for i, (bd, ni) in enumerate(zip(d.blocks_override, blocks, strict=True)):
                    if bd is not None and bd.X is not None:
                        _check_xy_shapes(bd.X, bd.Y, ni, 1, f"design.blocks_override[{i}]")
        else:
            if d.blocks_override is not None:
                raise FieldError(
                    "design.blocks_override", "only for multi-input specs (blocks with > 1 block)"
                )
            if d.X is not None:
                _check_xy_shapes(d.X, d.Y, n, m, "design")

    # -- accessors -----------------------------------------------------------

    @property
    def source(self) -> str:
        """Where the spec came from (file path or '<spec>')."""
        return self._source

    @property
    def overrides(self) -> list[str]:
        """The ``--set`` assignments applied on top of the file (recorded in the outputs)."""
        return list(self._overrides)

    @property
    def sha256(self) -> str | None:
        """sha256 (hex) of the spec file's bytes as read by :func:`load_spec` (None for a
        spec not read from a file)."""
        return self._sha256

    @property
    def n(self) -> int:
        return len(self.A)

    @property
    def m(self) -> int:
        return len(self.B[0])

    @property
    def n_tilde(self) -> int:
        """ñ of the whole pair (A, B)."""
        assert self._n_tilde is not None
        return self._n_tilde

    @property
    def is_multi(self) -> bool:
        """True for a multi-input spec (``blocks`` with more than one block)."""
        return len(self.block_sizes) > 1

    @property
    def auto_blocks(self) -> bool:
        """``blocks: auto`` on a multi-input plant: designed in the detected block
        coordinates z = T⁻¹x (:attr:`transform`), run in the user's x."""
        return self._transform is not None

    @property
    def transform(self) -> Any:
        """The detected :class:`~homdisc_cli.core.blockform.BlockForm` (``blocks: auto``), or
        None."""
        return self._transform

    @property
    def block_sizes(self) -> list[int]:
        if self._transform is not None:
            return list(self._transform.blocks)
        if self.blocks is None or self.blocks == "auto":
            return [self.n]
        return list(self.blocks)

    @property
    def mu_values(self) -> list[float]:
        """μ per block (length 1 for a single-input spec)."""
        return self._per_block("mu", self.mu, len(self.block_sizes))

    @property
    def rho_values(self) -> list[float]:
        return self._per_block("rho", self.rho, len(self.block_sizes))

    def A_array(self) -> np.ndarray:
        return np.array(self.A, dtype=float)

    def B_array(self) -> np.ndarray:
        return np.array(self.B, dtype=float)

    def require_simulation(self) -> SimulationSpec:
        """The ``simulation:`` section; a SpecError naming the file when it is absent."""
        if self.simulation is None:
            raise SpecError(
                f"{self.source}: simulation: required key is missing (simulate needs "
                "simulation.x0 and simulation.t_final; design and certify do not)"
            )
        return self.simulation

    def x0_array(self) -> np.ndarray:
        return np.array(self.require_simulation().x0, dtype=float)

    def perturbation_channel(self) -> np.ndarray | None:
        """E (n×p) of x' = Ax + Bu + E q_p: None for ``state`` (E = I), B for ``input``,
        the given matrix otherwise; None when there is no perturbation."""
        pert = self.noise.perturbation if self.noise is not None else None
        if pert is None or pert.channel == "state":
            return None
        if pert.channel == "input":
            return self.B_array()
        return np.array(pert.channel, dtype=float)

    def X_array(self) -> np.ndarray | None:
        return None if self.design.X is None else np.array(self.design.X, dtype=float)

    def Y_array(self) -> np.ndarray | None:
        return None if self.design.Y is None else np.array(self.design.Y, dtype=float)

    def block_arrays(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """[(A_i, B_i)] of the diagonal blocks (one block = (A, B))."""
        A, B = self.A_array(), self.B_array()
        if not self.is_multi:
            return [(A, B)]
        if self._transform is not None:
            A, B = self._transform.Az, self._transform.Bz
        return [(A[s, s], B[s, i : i + 1]) for i, s in enumerate(block_slices(self.block_sizes))]

    def design_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``design.design_controller`` (single-input spec)."""
        if self.is_multi:
            raise SpecError(f"{self.source}: multi-input spec: use multi_design_kwargs()")
        return dict(
            A=self.A_array(),
            B=self.B_array(),
            mu=self.mu_values[0],
            rho=self.rho_values[0],
            X=self.X_array(),
            Y=self.Y_array(),
            normalization=self.design.normalization,
            objective=self.design.objective,
            method=self.design.method,
        )

    def multi_design_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``multi.design_blocks`` (multi-input spec).

        ``overrides[i]`` is ``(X_i, Y_i)`` or ``None`` (solve the SDP for block i).
        """
        nblk = len(self.block_sizes)
        ov = self.design.blocks_override or [None] * nblk
        overrides = [
            None if (b is None or b.X is None)
            else (np.array(b.X, dtype=float), np.array(b.Y, dtype=float))
            for b in ov
        ]
        return dict(
            A=self.A_array(),
            B=self.B_array(),
            blocks="auto" if self._transform is not None else self.block_sizes,
            mu=self.mu_values,
            rho=self.rho_values,
            overrides=overrides,
            normalization=self.design.normalization,
            objective=self.design.objective,
            method=self.design.method,
        )


def _block_form_hint(A: np.ndarray, B: np.ndarray, blocks: list[int] | None) -> str:
    """'; ' + what to provide instead (and a detected block form, if any), from
    :func:`homdisc_cli.core.blockform.block_form_hint`; '' if that fails (a hint never breaks
    validation). Only evaluated on the error path."""
    try:
        return "; " + block_form_hint(A, B, blocks)
    except Exception:  # noqa: BLE001 - best-effort hint
        return ""


def _check_xy_shapes(X: Matrix, Y: Matrix | None, n: int, m: int, prefix: str) -> None:
    sx = _shape_of(X, f"{prefix}.X")
    if sx != (n, n):
        raise FieldError(f"{prefix}.X", f"must be {n}×{n} (n×n), got {_shape_str(sx)}")
    assert Y is not None
    sy = _shape_of(Y, f"{prefix}.Y")
    if sy != (m, n):
        raise FieldError(f"{prefix}.Y", f"must be {m}×{n} (m×n), got {_shape_str(sy)}")
