"""The one-step ratio table of certify --verified (homdisc_cli.verified.ratio): its bounds
against the float kernel of the certificate (an independent implementation of the
closed loop), the tail recursion against float trajectories from states of every norm in
the interval, and a box of the k > 1 search that only the tail decides, against its point
values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import config_design, unit_samples

pytest.importorskip("flint")

from homdisc_cli.certificate.driver import theta_norms  # noqa: E402
from homdisc_cli.verified import arb as ab  # noqa: E402
from homdisc_cli.verified import kstar as ks  # noqa: E402
from homdisc_cli.verified import ratio  # noqa: E402
from homdisc_cli.verified.model import ArbModel  # noqa: E402

# float Θ_k and ‖·‖_d are accurate to a small multiple of eps·κ with κ ≲ 1e4 (P's
# condition number) for these designs: 1e-9 is wide but meaningful (as in the k > 1 tests)
FLOAT_TOL = 1e-9


_design = config_design


@pytest.fixture(scope="module", params=["paper_si_ft", "paper_si_fxt"])
def table(request):
    d = _design(request.param)
    with ab.precision(128):
        m = ArbModel(d)
        yield d, m, ratio.RatioTable(m)


_unit_samples = unit_samples


def test_cells_tile_the_positive_axis_and_hold_their_points():
    rng = np.random.default_rng(0)
    xs = list(10.0 ** rng.uniform(-6, 3, 200))
    xs += [ratio.RatioTable.edges(g)[0] for g in (-3000, -1, 0, 1, 511, 512, 5000)]
    for x in xs:
        g = ratio.RatioTable.index(x)
        a, b = ratio.RatioTable.edges(g)
        assert a <= x < b
        assert ratio.RatioTable.edges(g + 1)[0] == b  # neighbours share their end


def test_the_table_encloses_the_one_step_ratio_of_the_float_kernel(table):
    d, m, t = table
    V = _unit_samples(d, 200, 1)
    with ab.precision(128):
        for x in (0.05, 0.2, 0.45, 0.7, 0.83, 0.97, 1.0, 1.2, 2.5):
            lo, hi = t.bounds(x, x)
            assert math.isfinite(hi), x
            r = theta_norms(d, [x], V, 1)[0, 0]
            r = np.log(r[r > 0])
            assert r.max() <= hi + FLOAT_TOL, x
            assert r.min() >= lo - FLOAT_TOL, x
            # the bound is of the sphere's worst direction, not vacuous: within the
            # P-norm lemma's loss (ln‖w‖_P/β vs /β̄) of the sampled worst
            assert hi <= abs(r.max()) * 4 + 1.0, x


def test_the_tail_bounds_float_trajectories_from_every_norm_in_the_interval(table):
    d, m, t = table
    mu = d.mu
    V = _unit_samples(d, 40, 2)
    rng = np.random.default_rng(3)
    with ab.precision(128):
        # two steps need the lower bound of the first: proven where M is far from singular
        # (small δ'; for μ < 0 above δ' ≈ 0.2 it is not, and the tail stops after one)
        for dlo, dhi, L, U, steps in ((0.6, 0.62, -2.0, -1.2, 1), (0.05, 0.06, -0.3, 0.0, 2),
                                      (1.1, 1.15, -1.0, -0.6, 1)):
            Ut = ratio.ratio_tail(t, dlo, dhi, L, U, steps)
            assert Ut is not None
            for _ in range(25):
                delta = rng.uniform(dlo, dhi)
                lvl = rng.uniform(L, U)
                # homogeneity: from ‖y‖_d = e^l the trajectory is e^l times the one of the
                # unit vector with δ e^{μl}
                r = theta_norms(d, [delta * math.exp(mu * lvl)], V, steps)[steps - 1, 0]
                r = r[r > 0]
                assert (lvl + np.log(r)).max() <= Ut + FLOAT_TOL


def test_from_every_smaller_norm_the_settled_steps_are_bounded_too():
    """μ < 0 (paper_si_ft), no lower end of the norm: for ln‖y‖_d ≤ ln δ/|μ| the step is
    the settled linear one, bounded through ‖I + E_0(δ)‖_P (the tail's piece for all of
    (−∞, l_c]). Float trajectories from norms down to e^{−40} (effective δ' up to
    e^{10}·δ, far into the settled range) must stay below the bound."""
    d = _design("paper_si_ft")
    V = _unit_samples(d, 40, 6)
    rng = np.random.default_rng(7)
    with ab.precision(128):
        t = ratio.RatioTable(ArbModel(d))
        for dlo, dhi, U, steps in ((0.6, 0.62, -1.2, 1), (0.3, 0.31, -2.0, 2)):
            Ut = ratio.ratio_tail(t, dlo, dhi, -math.inf, U, steps)
            assert Ut is not None and Ut < U + 3.0
            for lvl in np.concatenate([rng.uniform(-40, U, 20), [U, -6.0, -30.0]]):
                if lvl > U:
                    continue
                delta = rng.uniform(dlo, dhi)
                r = theta_norms(d, [delta * math.exp(d.mu * lvl)], V, steps)[steps - 1, 0]
                r = r[r > 0]
                if r.size:
                    assert (lvl + np.log(r)).max() <= Ut + FLOAT_TOL


def test_first_step_bounds_replace_the_tables_only_where_tighter(table):
    d, m, t = table
    with ab.precision(128):
        base = ratio.ratio_tail(t, 0.6, 0.62, -2.0, -1.2, 1)
        tight = ratio.ratio_tail(t, 0.6, 0.62, -2.0, -1.2, 1, first=(-math.inf, -3.0))
        loose = ratio.ratio_tail(t, 0.6, 0.62, -2.0, -1.2, 1, first=(-math.inf, 50.0))
    assert tight <= -1.2 - 3.0 + 1e-12 < base
    assert loose == base


def test_a_box_only_the_tail_decides_is_proven_and_holds_its_point_values():
    """paper_si_ft, k = 3: on this box the second state is too spread for its log-norm
    (the Taylor models alone leave it open); its norm is bounded by ‖w‖_P, and the last
    step by the ratio table proves it. The float kernel at points of the box must lie
    below the bound."""
    d = _design("paper_si_ft")
    box = ks.Box(0, (0.6, 0.606), ((0.2, 0.26), (-0.3, -0.24)))
    with ab.precision(128):
        m = ArbModel(d)
        fr = ks.Frame(m)
        fr.use_ratio_table = False
        off = ks.tm_theta_log(fr, box, 3)
        assert off is None or not off[0] < 0
        fr = ks.Frame(m)
        on = ks.tm_theta_log(fr, box, 3)
        assert on is not None and on[0] < 0 and ks.is_upper_only(on[0])
        U = ab.upper(on[0])
        rng = np.random.default_rng(5)
        vs, ds = [], rng.uniform(*box.d, 6)
        for _ in range(30):
            a, b = rng.uniform(*box.x[0]), rng.uniform(*box.x[1])
            v = ks.face_vector(fr, 0, [(a, a), (b, b)])
            vs.append([float(v[i, 0].mid()) for i in range(d.n)])
    V = np.array(vs)
    V /= np.sqrt(np.einsum("ij,jk,ik->i", V, d.P, V))[:, None]
    r = theta_norms(d, ds, V, 3)[2]
    assert np.log(r[r > 0]).max() <= U + FLOAT_TOL
