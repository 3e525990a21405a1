"""Generate dependency-free C99 for the sampled-time controller of a design.

The generated ``NAME.c`` repeats, operation by operation, the single-state reference paths
of the Python core:

- the canonical homogeneous norm ‖x‖_d (the bracket of Theorem 1):
  ``Dilation.lognorm1_z`` — safeguarded Newton on ln f(s), f(s) = ‖d(−s)x‖², in log space
  (x = m·x̂ with m = max|x_i|; every exponential is of a logarithm), inside the bracket
  [ln‖x‖/α, ln‖x‖/β], bisection when a Newton step leaves it, at most ``MAX_NEWTON``
  iterations;
- the consistent control ũ_h(x) = e_nᵀW_h⁻¹(Q_{nh}(‖x‖_d) − A_hⁿ)x (the reduced consistent
  scheme of the paper): ``Sampler.consistent_u1`` (direct formula, same tables, same order
  of the sums, so that on the same C library the results agree to the last bits even where
  the formula cancels) and ``Sampler._block_quad1`` (the cancellation-free quadrature form
  used where δ_eff is small, with the same switching rule μ·s ≤ ln(δ_switch/(|μ|ρnh)));
- the explicit scheme u(x) = K0x + ‖x‖_d^{1+μ}K d(−ln‖x‖_d)x (homogeneous feedback of
  Theorem 3 held over the sample): ``control.continuous_control1``.

Where the result is well conditioned (the whole Theorem 1 bracket in the quadrature region,
the explicit scheme) the norm uses a cheaper evaluation of the same Newton iteration (n scaled
exponentials per step instead of one per pair); where the loop reaches the origin within nh
for the whole bracket (μ < 0) no norm is needed (u = −e_nᵀW_h⁻¹A_hⁿx).

Multi-input plants (Assumption 2) get one function for the whole plant; input i is computed
from the states of block i only, with the block's own tables.

Everything that depends only on the design and h is a ``static const`` table; the code has
no global mutable state, calls no allocator and includes only ``<math.h>``.
"""

from __future__ import annotations

import keyword
import re
from dataclasses import dataclass
from string import Template

from .. import registry
from ..errors import SpecError
from .tables import BlockTables, PlantTables, newton_constants

__all__ = [
    "EXPORT_SCHEMES",
    "PRECISIONS",
    "MAX_NEWTON",
    "STATUS",
    "PATHS",
    "Generated",
    "generate",
    "check_prefix",
    "check_options",
    "default_prefix",
]

EXPORT_SCHEMES = registry.EXPORT_SCHEMES
PRECISIONS = registry.EXPORT_PRECISIONS
#: Newton iteration cap of the generated norm (the Python core's ``maxiter``): a hard bound
#: for the worst-case execution time; a call that hits it returns ``NAME_ERR_NEWTON``
MAX_NEWTON = newton_constants()["maxiter"]

#: status codes of NAME_control (value, macro suffix, meaning, what u holds)
STATUS = (
    (0, "OK", "success", "the control"),
    (1, "ERR_NONFINITE", "some x_i is NaN or ±inf",
     "u = 0 (the norm of such a state is undefined; the function keeps no state, so it "
     "cannot return a previous value: hold or saturate in the caller)"),
    (2, "ERR_NEWTON", f"the norm's Newton iteration hit the cap of {MAX_NEWTON} iterations "
     "without meeting its stopping rule (never observed)",
     "u from the last iterate, which lies inside the Theorem 1 bracket: usable, but check"),
    (3, "ERR_OVERFLOW", "x is finite but a component of u is not representable (|u| beyond "
     "the double range, e.g. the explicit scheme with μ > 0 at ‖x‖ ~ 1e300)",
     "u = 0"),
)

#: values of info->path[i] (which formula computed u_i)
PATHS = (
    (0, "ZERO", "x_i = 0 (u_i = 0)"),
    (1, "DIRECT", "direct formula"),
    (2, "QUAD", "quadrature form (far from the time scale of h)"),
    (3, "REACHED", "the continuous loop reaches the origin within nh (μ < 0): "
     "u = −e_nᵀW_h⁻¹A_hⁿx"),
    (4, "SCALED", "direct formula, log-scaled (|σ| huge)"),
    (5, "EXPLICIT", "explicit scheme"),
)

_C_KEYWORDS = {
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else",
    "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long", "register",
    "restrict", "return", "short", "signed", "sizeof", "static", "struct", "switch",
    "typedef", "union", "unsigned", "void", "volatile", "while", "main",
}
#: longest prefix (the longest generated name, NAME_control_info, stays below 80 characters)
PREFIX_MAX = 64
#: names reserved by the C standard and its library for the implementation or future use
#: (C99 7.1.3, 7.26): a generated name starting like this could clash with <math.h>,
#: <stdio.h> (the harness) or their include guards
_RESERVED = (
    (r"_.*", "names starting with '_' are reserved (e.g. '_MATH', '_STDIO' are header guards)"),
    (r".*__.*", "names containing '__' are reserved"),
    (r".*_", "a trailing '_' would make '__' in the generated names"),
    (r"E[0-9A-Z].*", "E followed by a digit or capital is reserved for <errno.h>"),
    (r"(is|to|str|mem|wcs)[a-z].*", "is/to/str/mem/wcs followed by a lowercase letter are "
     "reserved library names"),
    (r"(LC_|SIG_?)[A-Z].*", "LC_ and SIG names are reserved for <locale.h>, <signal.h>"),
    (r"(FP|MATH|INT|UINT|FLT|DBL|LDBL)_.*", "the math/limits macro namespaces (FP_, MATH_, "
     "INT_, FLT_, DBL_, ...) belong to the standard headers"),
)


def check_prefix(prefix: str) -> str:
    """A C identifier usable as the prefix of every generated name: letters, digits and
    '_', not starting with a digit, not a keyword, at most :data:`PREFIX_MAX` characters,
    and none of the names the C standard reserves (:data:`_RESERVED`). SpecError (exit 2)
    naming the rule otherwise."""
    p = prefix or ""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", p) or len(p) > PREFIX_MAX:
        raise SpecError(
            f"--prefix: {prefix!r} is not usable as a C identifier prefix "
            f"(letters, digits and '_', not starting with a digit, at most {PREFIX_MAX} "
            "characters)"
        )
    if p in _C_KEYWORDS or p.lower() in _C_KEYWORDS:
        raise SpecError(f"--prefix: {prefix!r} is a C keyword; choose another name")
    for pat, why in _RESERVED:
        if re.fullmatch(pat, p):
            raise SpecError(f"--prefix: {prefix!r} is reserved in C: {why}")
    return prefix


#: placeholder prefix the C text is built with before the internal names are moved into
#: the user's namespace (contains neither 'hd_' nor 'HD_')
_P0 = "homdiscpubprefix"


def _namespace(text: str, prefix: str) -> str:
    """The generated C text with its internal names (hd_*, HD_*) moved to NAME_i_* /
    NAME_I_*, and the placeholder public prefix replaced by NAME: no internal name can
    equal a public one (NAME_control, NAME_info, NAME_PATH_ZERO, ...) for any prefix,
    'hd' and 'HD' included."""
    text = re.sub(r"\bhd_", f"{_P0}_i_", text)
    text = re.sub(r"\bHD_", f"{_P0.upper()}_I_", text)
    return text.replace(_P0.upper(), prefix.upper()).replace(_P0, prefix)


def check_options(scheme: str, precision: str) -> None:
    """SpecError naming the valid values unless scheme and precision are known."""
    registry.check_name(scheme, EXPORT_SCHEMES, "export scheme", "--scheme")
    registry.check_name(precision, PRECISIONS, "precision", "--precision")


def default_prefix(name: str | None) -> str:
    """The spec name made a C identifier (``paper-si-ft`` -> ``paper_si_ft``)."""
    p = re.sub(r"[^A-Za-z0-9_]", "_", name or "")
    p = re.sub(r"_+", "_", p).strip("_")[:PREFIX_MAX].rstrip("_")
    try:
        if p and not keyword.iskeyword(p):
            return check_prefix(p)
    except SpecError:
        pass
    return ("homdisc_" + p)[:PREFIX_MAX].rstrip("_") if p else "homdisc"


@dataclass
class Generated:
    """The generated files (name -> text) and what they contain."""

    prefix: str
    scheme: str
    precision: str
    files: dict[str, str]
    n: int
    m: int


# ----------------------------------------------------------------------------- literals
def _lit(v: float, single: bool) -> str:
    v = float(v)
    if v != v:
        raise ValueError("NaN in a generated table")
    if v in (float("inf"), float("-inf")):
        return ("-" if v < 0 else "") + "HUGE_VAL"
    if single:
        import numpy as np

        v = float(np.float32(v))
        s = repr(v)
        return s + "f"
    return repr(v)


def _arr(name: str, vals, single: bool, ctype: str = "hd_real") -> str:
    vals = list(vals)
    if not vals:
        return f"/* {name}: empty */"
    if ctype == "int":
        body = ", ".join(str(int(v)) for v in vals)
    else:
        body = ", ".join(_lit(v, single) for v in vals)
    lines, cur = [], ""
    for tok in body.split(", "):
        if len(cur) + len(tok) > 88:
            lines.append(cur.rstrip())
            cur = ""
        cur += tok + ", "
    lines.append(cur.rstrip().rstrip(","))
    inner = "\n    ".join(lines)
    return f"static const {ctype} {name}[{len(vals)}] = {{\n    {inner}\n}};"


def _flat(M) -> list:
    return [v for row in M for v in row]


# ----------------------------------------------------------------------------- C text
_HEADER = Template(r"""/* ${prefix}.h - ${what}
 * Generated by homdisc ${version} from ${source}; do not edit (re-run homdisc export).
 * C99, no allocation, no global mutable state; the implementation includes only <math.h>.
 */
#ifndef ${PREFIX}_H
#define ${PREFIX}_H

#define ${PREFIX}_N ${n}            /* states */
#define ${PREFIX}_M ${m}            /* inputs */
#define ${PREFIX}_H_SAMPLE ${h}     /* sampling period h the tables were computed for */
#define ${PREFIX}_MAX_NEWTON ${maxit} /* Newton iteration cap of the norm (real-time bound) */

/* status codes returned by ${prefix}_control */
${status_defs}

/* info->path[i]: which formula computed u_i */
${path_defs}

typedef struct {
    int newton_iters[${PREFIX}_M]; /* Newton iterations of block i's norm (0 for x_i = 0) */
    int path[${PREFIX}_M];         /* ${PREFIX}_PATH_* */
} ${prefix}_info;

/* u = ${law} for the measured state x (u_i from block i's states only).
 * Returns ${PREFIX}_OK or an error status (see the README for what u holds then). */
int ${prefix}_control(const double x[${PREFIX}_N], double u[${PREFIX}_M]);

/* the same, and fills *info when info is not a null pointer */
int ${prefix}_control_info(const double x[${PREFIX}_N], double u[${PREFIX}_M],
                           ${prefix}_info *info);

#endif /* ${PREFIX}_H */
""")

_SOURCE_HEAD = Template(r"""/* ${prefix}.c - ${what}
 * Generated by homdisc ${version} from ${source}; do not edit (re-run homdisc export).
 *
 * ${design_line}
 * Sampling period h = ${h}; every table below is for this h (and this design) only.
 * Working precision: ${real}${single_note}.
 * The arithmetic repeats the Python reference (homdisc_cli.dilation.Dilation.lognorm1_z,
 * homdisc_cli.sampling.Sampler.consistent_u1 / _block_quad1) operation by operation; do not
 * compile with -ffast-math (or FMA contraction) if you want agreement to the last bits.
 */
#include <math.h>
#include "${prefix}.h"

typedef ${real} hd_real;

#define HD_NMAX ${nmax}
#define HD_PMAX ${pmax}
#define HD_QMAX ${qmax}
#define HD_MAXIT ${PREFIX}_MAX_NEWTON
#define HD_TOL ${tol}          /* Newton stops when |s_new - s| <= HD_TOL (1 + |s|) */
#define HD_ACC ${acc}          /* ... or when an accepted step is below HD_ACC (1 + |s|) */
#define HD_PAD ${pad}          /* relative widening of the Theorem 1 bracket */
#define HD_TMAX ${tmax}        /* exponents above this: sums are scaled by the largest one */
#define HD_CLIP ${clip}        /* exp saturates to HUGE_VAL above this */
#define HD_SIGMA_MAX ${sigmax} /* |sigma| lam_max beyond this: log-scaled direct formula */
#define HD_TINY ${tiny}
#define HD_TINY_ANGLE ${tiny_angle} /* |a| below: cos a = 1 and sin a = a in this precision */
#define HD_MARGIN ${margin} /* relative margin of the switch tests made on the bracket */
#define HD_QUAD_REF_NEWTON 1 /* quadrature region: the reference's Newton too */
#define HD_EXP ${fexp}
#define HD_LOG ${flog}
#define HD_LOG1P ${flog1p}
#define HD_EXPM1 ${fexpm1}
#define HD_COS ${fcos}
#define HD_SIN ${fsin}
#define HD_FABS ${ffabs}
#define HD_COPYSIGN ${fcopysign}

/* the tables of one single-input block (Assumption 2: input i uses block i only) */
typedef struct {
    int n, off, v_identity, npairs, nq, kr_zero, nmodes;
    const hd_real *V, *Vinv, *lam, *P;  /* G_d = V diag(lam) V^-1, weight P */
    const int *pi, *pj;                 /* pairs i <= j of f(s) = sum w_ij H_ij z_i z_j */
    const hd_real *ph, *php, *pe;       /* w_ij H_ij, w_ij H'_ij, lam_i + lam_j */
    hd_real alpha, beta;                /* Theorem 1 bracket slopes */
    const hd_real *K, *K0;
    const hd_real *a, *mcr, *mci, *rr, *ri, *kr, *ki, *wl; /* direct formula */
    hd_real lam_max, mu, rho, log_coef, rho_mu, mus_switch;
    const hd_real *lq, *gq, *cr, *ci, *qkr, *qki; /* quadrature: t_j/nh, weights, modes */
} hd_block;

/* the state in the eigenbasis of G_d: x = mx V c, lch = ln|c|, lm = ln mx; and a cheap
 * Theorem 1 bracket [lo, hi] of ln||x||_d (from c' H c) with the Rayleigh start s0 */
typedef struct {
    hd_real xh[HD_NMAX], c[HD_NMAX], lch[HD_NMAX], lm, lo, hi, s0;
} hd_prep;

/* the bracket [ln||x||/alpha, ln||x||/beta] widened by HD_PAD, and the start s0 */
static void hd_bracket(const hd_block *b, hd_real f0, hd_real g0, hd_real lm, hd_real *lo,
                       hd_real *hi, hd_real *s0)
{
    hd_real ln_p = lm + (hd_real)0.5 * HD_LOG(f0), b1, b2, pad, s; /* ln||x|| */
    b1 = ln_p / b->alpha;
    b2 = ln_p / b->beta;
    if (b1 <= b2) {
        *lo = b1;
        *hi = b2;
    } else {
        *lo = b2;
        *hi = b1;
    }
    pad = HD_PAD * (1 + HD_FABS(*hi) + HD_FABS(*lo));
    *lo = *lo - pad;
    *hi = *hi + pad;
    /* start: the Newton step from s = 0 (a Rayleigh-quotient estimate) */
    s = g0 > 0 ? 2 * ln_p * f0 / g0 : (hd_real)0.5 * (*lo + *hi);
    if (!(*lo <= s && s <= *hi))
        s = (hd_real)0.5 * (*lo + *hi);
    *s0 = s;
}

/* x'Px of the normalized state (used when the eigenbasis form rounds to <= 0) */
static hd_real hd_xpx(const hd_block *b, const hd_real *xh)
{
    const int n = b->n;
    int i, j;
    hd_real f0 = 0;
    for (i = 0; i < n; i++) {
        hd_real acc = 0;
        for (j = 0; j < n; j++)
            acc += b->P[i * n + j] * xh[j];
        f0 += xh[i] * acc;
    }
    return f0;
}

/* returns 0 for x = 0 */
static int hd_prepare(const hd_block *b, const double *x, hd_prep *p)
{
    const int n = b->n;
    int i, j, k;
    double mx = 0.0;
    hd_real f0 = 0, g0 = 0;
    for (i = 0; i < n; i++) {
        double v = fabs(x[i]);
        if (v > mx)
            mx = v;
    }
    if (mx == 0.0)
        return 0;
    for (i = 0; i < n; i++)
        p->xh[i] = (hd_real)(x[i] / mx);
    p->lm = (hd_real)log(mx);
    if (b->v_identity) {
        for (i = 0; i < n; i++)
            p->c[i] = p->xh[i];
    } else {
        for (i = 0; i < n; i++) {
            hd_real acc = 0;
            for (j = 0; j < n; j++)
                acc += b->Vinv[i * n + j] * p->xh[j];
            p->c[i] = acc;
        }
    }
    for (i = 0; i < n; i++)
        p->lch[i] = p->c[i] != 0 ? HD_LOG(HD_FABS(p->c[i])) : (hd_real)-HUGE_VAL;
    for (k = 0; k < b->npairs; k++) {
        hd_real cc = p->c[b->pi[k]] * p->c[b->pj[k]];
        f0 += b->ph[k] * cc;
        g0 += b->php[k] * cc;
    }
    if (!(f0 > 0)) {
        f0 = hd_xpx(b, p->xh);
        g0 = 0;
    }
    hd_bracket(b, f0, g0, p->lm, &p->lo, &p->hi, &p->s0);
    return 1;
}

/* z = V^-1 d(-s) x from the prepared state */
static void hd_z(const hd_block *b, const hd_prep *p, hd_real s, hd_real *z)
{
    int i;
    for (i = 0; i < b->n; i++) {
        if (p->c[i] != 0) {
            hd_real e = p->lch[i] + p->lm - s * b->lam[i];
            z[i] = HD_COPYSIGN(e < HD_CLIP ? HD_EXP(e) : (hd_real)HUGE_VAL, p->c[i]);
        } else {
            z[i] = 0;
        }
    }
}

/* one safeguarded Newton step on ln f; returns 1 when the stopping rule is met */
static int hd_step(hd_real lf, hd_real f, hd_real g, hd_real *s, hd_real *lo, hd_real *hi)
{
    hd_real step = lf * f / (g > HD_TINY ? g : HD_TINY), s_new, sc; /* Newton on ln f */
    int bad;
    if (lf > 0)
        *lo = *s;
    else if (lf < 0)
        *hi = *s;
    s_new = *s + step;
    bad = !(*lo <= s_new && s_new <= *hi);
    if (bad)
        s_new = (hd_real)0.5 * (*lo + *hi); /* bisection */
    sc = 1 + HD_FABS(*s);
    bad = HD_FABS(s_new - *s) <= HD_TOL * sc || lf == 0
          || (!bad && HD_FABS(step) <= HD_ACC * sc);
    *s = s_new;
    return bad;
}

/* ln||x||_d, the same iteration with f = z~' H z~ from n scaled exponentials
 * (z~_i = e^{E_i - M}, f = e^{2M} f~): for states where the result is well conditioned
 * (the quadrature form, the explicit scheme). Same bracket, safeguard and stopping rule. */
static int hd_newton_fast(const hd_block *b, const hd_prep *p, hd_real *sout, hd_real *z,
                          int *conv)
{
    const int n = b->n;
    int i, k, it = 0;
    hd_real lo = p->lo, hi = p->hi, s = p->s0, zt[HD_NMAX];
    *conv = 0;
    while (it < HD_MAXIT) {
        hd_real f = 0, g = 0, M = (hd_real)-HUGE_VAL;
        it++;
        for (i = 0; i < n; i++) {
            hd_real e = p->lch[i] + p->lm - s * b->lam[i];
            zt[i] = e; /* c_i = 0: -inf */
            if (e > M)
                M = e;
        }
        for (i = 0; i < n; i++)
            zt[i] = p->c[i] != 0 ? HD_COPYSIGN(HD_EXP(zt[i] - M), p->c[i]) : 0;
        for (k = 0; k < b->npairs; k++) {
            hd_real zz = zt[b->pi[k]] * zt[b->pj[k]];
            f += b->ph[k] * zz;
            g += b->php[k] * zz;
        }
        if (hd_step(2 * M + HD_LOG(f > HD_TINY ? f : HD_TINY), f, g, &s, &lo, &hi)) {
            *conv = 1;
            break;
        }
    }
    hd_z(b, p, s, z);
    *sout = s;
    return it;
}
""")

_CONSISTENT = Template(r"""
/* ln||x||_d by the reference's own sequence of operations (Dilation.lognorm1_z): f as a
 * sum of one exponential per pair, so that s agrees with it to the last bit where the
 * consistent control cancels. Returns the iterations; *conv = 1 when the stopping rule
 * was met (else the cap was hit). */
static int hd_newton_ref(const hd_block *b, const hd_prep *p, hd_real *sout, hd_real *z,
                         int *conv)
{
    int i, j, k, it = 0, nt = 0;
    hd_real ta[HD_PMAX], tap[HD_PMAX], tl[HD_PMAX], te[HD_PMAX];
    hd_real two_lm = 2 * p->lm, f0 = 0, g0 = 0, lo, hi, s;
    for (k = 0; k < b->npairs; k++) {
        i = b->pi[k];
        j = b->pj[k];
        if (p->c[i] != 0 && p->c[j] != 0) {
            hd_real sg = ((p->c[i] > 0) == (p->c[j] > 0)) ? 1 : -1;
            hd_real aa = sg * b->ph[k], ap = sg * b->php[k], lij = p->lch[i] + p->lch[j];
            hd_real w = HD_EXP(lij);
            f0 += aa * w;
            g0 += ap * w;
            ta[nt] = aa;
            tap[nt] = ap;
            tl[nt] = lij + two_lm;
            te[nt] = b->pe[k];
            nt++;
        }
    }
    if (!(f0 > 0)) { /* rounding in the eigenbasis: the quadratic form directly */
        f0 = hd_xpx(b, p->xh);
        g0 = 0;
    }
    hd_bracket(b, f0, g0, p->lm, &lo, &hi, &s);
    *conv = 0;
    while (it < HD_MAXIT) {
        hd_real f = 0, g = 0, M = 0, t, w;
        int big = 0;
        it++;
        for (k = 0; k < nt; k++) {
            t = tl[k] - te[k] * s;
            if (t > HD_TMAX) {
                big = 1;
                break;
            }
            w = HD_EXP(t);
            f += ta[k] * w;
            g += tap[k] * w;
        }
        if (big) { /* would overflow: f = e^M f~ with M the largest exponent */
            M = tl[0] - te[0] * s;
            for (k = 1; k < nt; k++) {
                t = tl[k] - te[k] * s;
                if (t > M)
                    M = t;
            }
            f = 0;
            g = 0;
            for (k = 0; k < nt; k++) {
                w = HD_EXP(tl[k] - te[k] * s - M);
                f += ta[k] * w;
                g += tap[k] * w;
            }
        }
        if (hd_step(M + HD_LOG(f > HD_TINY ? f : HD_TINY), f, g, &s, &lo, &hi)) {
            *conv = 1;
            break;
        }
    }
    hd_z(b, p, s, z);
    *sout = s;
    return it;
}

/* s_hat(t, e^s) of the closed-form flow from a = mu s + ln(|mu| rho t); *alive = 0 when
 * the continuous loop reaches the origin within t (mu < 0) */
static hd_real hd_shat(const hd_block *b, hd_real a, int *alive)
{
    *alive = 1;
    if (b->mu > 0)
        return (a > 0 ? a + HD_LOG1P(HD_EXP(-a)) : HD_LOG1P(HD_EXP(a))) / b->rho_mu;
    if (a >= 0) {
        *alive = 0;
        return 0;
    }
    return HD_LOG(-HD_EXPM1(a)) / b->rho_mu;
}

/* cancellation-free quadrature form of the consistent control (states far from the time
 * scale of h): u = sum_j g_j exp((1+mu)(s - rho sh_j)) Re(K e^{At sh_j} y), with
 * K e^{At sh} y = K y + Re sum_k c_k (e^{z_k sh} - 1) (the O(sh) part through the modes,
 * e^{ib} - 1 = 2i sin(b/2) e^{ib/2}: no loss of the modes' conditioning at small sh) */
static double hd_quad(const hd_block *b, hd_real s, const hd_real *z)
{
    const int n = b->n;
    int i, j, k;
    hd_real y[HD_NMAX], cre[HD_NMAX], cim[HD_NMAX], E[HD_QMAX], Rj[HD_QMAX], Emax, ed, ky = 0;
    double acc = 0.0;
    if (b->v_identity) {
        for (i = 0; i < n; i++)
            y[i] = z[i];
    } else {
        for (i = 0; i < n; i++) {
            hd_real v = 0;
            for (j = 0; j < n; j++)
                v += b->V[i * n + j] * z[j];
            y[i] = v;
        }
    }
    for (i = 0; i < n; i++)
        ky += b->K[i] * y[i];
    for (k = 0; k < b->nmodes; k++) {
        hd_real vr = 0, vi = 0;
        for (j = 0; j < n; j++) {
            vr += b->cr[k * n + j] * y[j];
            vi += b->ci[k * n + j] * y[j];
        }
        cre[k] = vr;
        cim[k] = vi;
    }
    Emax = (hd_real)-HUGE_VAL;
    ed = HD_EXP(b->mu * s + b->log_coef); /* delta_eff = |mu| rho nh ||x||_d^mu */
    for (j = 0; j < b->nq; j++) {
        /* s_hat(t_j) = ln(1 + sign(mu) delta_eff t_j / nh) / (rho mu) */
        hd_real dj = ed * b->lq[j], sh, r = 0;
        if (b->mu < 0 && !(dj < 1)) { /* the loop reaches the origin before t_j */
            E[j] = (hd_real)-HUGE_VAL;
            Rj[j] = 0;
            continue;
        }
        sh = HD_LOG1P(b->mu < 0 ? -dj : dj) / b->rho_mu;
        r = ky;
        for (k = 0; k < b->nmodes; k++) {
            hd_real er = 0, ei = 0;
            if (b->qki[k] != 0) {
                hd_real hb = (hd_real)0.5 * b->qki[k] * sh, sn = HD_SIN(hb);
                er = -2 * sn * sn;
                ei = 2 * sn * HD_COS(hb);
            }
            if (b->qkr[k] != 0) {
                hd_real ea = HD_EXPM1(b->qkr[k] * sh);
                er = ea * (1 + er) + er;
                ei = ea * ei + ei;
            }
            r += cre[k] * er - cim[k] * ei;
        }
        E[j] = (1 + b->mu) * (s - b->rho * sh);
        Rj[j] = r;
        if (E[j] > Emax)
            Emax = E[j];
    }
    for (j = 0; j < b->nq; j++)
        if (Rj[j] != 0)
            acc += (double)(HD_EXP(E[j] - Emax) * Rj[j] * b->gq[j]);
    return acc * exp((double)Emax);
}

/* consistent control of one block: u = e_n' W_h^-1 (Q_nh(||x||_d) - A_h^n) x */
static int hd_block_u(const hd_block *b, const double *x, double *u, int *iters, int *path)
{
    const int n = b->n;
    int i, j, conv, alive;
    hd_real s, z[HD_NMAX], sh, sigma, wr[HD_NMAX], wi[HD_NMAX], marg;
    double lin = 0.0, q = 0.0;
    hd_prep p;
    for (i = 0; i < n; i++)
        lin += (double)b->wl[i] * x[i];
    if (!hd_prepare(b, x, &p)) {
        *iters = 0;
        *u = 0.0 - lin;
        *path = HD_PATH_ZERO;
        return 1;
    }
    /* the whole bracket is on one side of a switch (with a margin for rounding): the
     * formula is known before the norm; the quadrature form is well conditioned */
    marg = HD_MARGIN * (1 + HD_FABS(b->mu * p.lo) + HD_FABS(b->mu * p.hi));
    if (b->nq > 0 && b->mu * p.lo <= b->mus_switch - marg
        && b->mu * p.hi <= b->mus_switch - marg) {
        *iters = HD_QUAD_REF_NEWTON ? hd_newton_ref(b, &p, &s, z, &conv)
                                    : hd_newton_fast(b, &p, &s, z, &conv);
        *u = hd_quad(b, s, z);
        *path = HD_PATH_QUAD;
        return conv;
    }
    if (b->mu < 0 && b->mu * p.hi + b->log_coef >= marg) { /* origin reached within nh */
        *iters = 0;
        *u = 0.0 - lin;
        *path = HD_PATH_REACHED;
        return 1;
    }
    *iters = hd_newton_ref(b, &p, &s, z, &conv);
    if (b->nq > 0 && b->mu * s <= b->mus_switch) {
        *u = hd_quad(b, s, z);
        *path = HD_PATH_QUAD;
        return conv;
    }
    sh = hd_shat(b, b->mu * s + b->log_coef, &alive);
    if (!alive) {
        *u = 0.0 - lin;
        *path = HD_PATH_REACHED;
        return conv;
    }
    sigma = s - b->rho * sh;
    for (j = 0; j < n; j++) {
        hd_real rzr = 0, rzi = 0, ar = b->kr[j] * sh, ai = b->ki[j] * sh, l, er, ei;
        for (i = 0; i < n; i++) {
            rzr += b->rr[j * n + i] * z[i];
            rzi += b->ri[j * n + i] * z[i];
        }
        l = b->kr_zero ? 1 : HD_EXP(ar);
        if (HD_FABS(ai) < HD_TINY_ANGLE) { /* cos, sin of such an angle round to 1, ai */
            er = l;
            ei = l * ai;
        } else {
            er = l * HD_COS(ai);
            ei = l * HD_SIN(ai);
        }
        wr[j] = er * rzr - ei * rzi;
        wi[j] = er * rzi + ei * rzr;
    }
    if (HD_FABS(sigma) * b->lam_max < HD_SIGMA_MAX) {
        hd_real qr = 0;
        for (i = 0; i < n; i++) {
            hd_real re = 0;
            for (j = 0; j < n; j++)
                re += b->mcr[i * n + j] * wr[j] - b->mci[i * n + j] * wi[j];
            qr += b->a[i] * HD_EXP(b->lam[i] * sigma) * re;
        }
        q = (double)qr;
        *path = HD_PATH_DIRECT;
    } else { /* log-scaled: exp(ln|a_i re_i| + lam_i sigma), finite unless u overflows */
        for (i = 0; i < n; i++) {
            double re = 0.0, t;
            for (j = 0; j < n; j++)
                re += (double)b->mcr[i * n + j] * wr[j] - (double)b->mci[i * n + j] * wi[j];
            t = (double)b->a[i] * re;
            if (t != 0.0)
                q += copysign(exp(log(fabs(t)) + (double)b->lam[i] * (double)sigma), t);
        }
        *path = HD_PATH_SCALED;
    }
    *u = q - lin;
    return conv;
}
""")

_EXPLICIT = Template(r"""
/* explicit scheme of one block: u = K0 x + exp((1+mu) s) K y, y = d(-s) x */
static int hd_block_u(const hd_block *b, const double *x, double *u, int *iters, int *path)
{
    const int n = b->n;
    int i, j, conv;
    hd_real s, z[HD_NMAX], ky = 0;
    double k0x = 0.0, e;
    hd_prep p;
    for (i = 0; i < n; i++)
        k0x += (double)b->K0[i] * x[i];
    if (!hd_prepare(b, x, &p)) {
        *iters = 0;
        *u = k0x;
        *path = HD_PATH_ZERO;
        return 1;
    }
    *iters = hd_newton_fast(b, &p, &s, z, &conv);
    *path = HD_PATH_EXPLICIT;
    for (i = 0; i < n; i++) {
        hd_real y = 0;
        if (b->v_identity) {
            y = z[i];
        } else {
            for (j = 0; j < n; j++)
                y += b->V[i * n + j] * z[j];
        }
        ky += b->K[i] * y;
    }
    e = (1 + (double)b->mu) * (double)s;
    *u = k0x + (e < 709.0 ? exp(e) : HUGE_VAL) * (double)ky;
    return conv;
}
""")

_ENTRY = Template(r"""
int ${prefix}_control_info(const double x[${PREFIX}_N], double u[${PREFIX}_M],
                           ${prefix}_info *info)
{
    int i, all_conv = 1, bad = 0;
    for (i = 0; i < ${PREFIX}_N; i++) {
        if (!isfinite(x[i])) {
            for (i = 0; i < ${PREFIX}_M; i++) {
                u[i] = 0.0;
                if (info) {
                    info->newton_iters[i] = 0;
                    info->path[i] = HD_PATH_ZERO;
                }
            }
            return ${PREFIX}_ERR_NONFINITE;
        }
    }
    for (i = 0; i < ${PREFIX}_M; i++) {
        const hd_block *b = &hd_blocks[i];
        int iters, path;
        all_conv &= hd_block_u(b, x + b->off, &u[i], &iters, &path);
        if (!isfinite(u[i]))
            bad = 1;
        if (info) {
            info->newton_iters[i] = iters;
            info->path[i] = path;
        }
    }
    if (bad) {
        for (i = 0; i < ${PREFIX}_M; i++)
            u[i] = 0.0;
        return ${PREFIX}_ERR_OVERFLOW;
    }
    return all_conv ? ${PREFIX}_OK : ${PREFIX}_ERR_NEWTON;
}

int ${prefix}_control(const double x[${PREFIX}_N], double u[${PREFIX}_M])
{
    return ${prefix}_control_info(x, u, (${prefix}_info *)0);
}
""")

_HARNESS = Template(r"""/* ${prefix}_test.c - test harness for ${prefix}.c
 * (generated by homdisc ${version}).
 *
 *   ${prefix}_test [FILE]            read states (${n} numbers per line, separated by blanks
 *                                    or commas; "nan", "inf" allowed) from FILE or stdin and
 *                                    print one line per state:
 *                                    "status u_1..u_${m} iters_1..iters_${m} path_1..path_${m}"
 *   ${prefix}_test --bench FILE [R]  time ${prefix}_control over the states of FILE, R
 *                                    passes (default 200); prints ns per call
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "${prefix}.h"

#define MAX_STATES 100000
static double states[MAX_STATES][${PREFIX}_N];

static int parse_line(char *line, double *x)
{
    char *p = line, *end;
    int i;
    for (i = 0; i < ${PREFIX}_N; i++) {
        while (*p == ' ' || *p == '\t' || *p == ',')
            p++;
        x[i] = strtod(p, &end);
        if (end == p)
            return 0;
        p = end;
    }
    return 1;
}

static long read_states(FILE *f)
{
    char line[4096];
    long k = 0;
    while (k < MAX_STATES && fgets(line, sizeof line, f)) {
        if (line[0] == '#' || line[0] == '\n')
            continue;
        if (!parse_line(line, states[k])) {
            fprintf(stderr, "${prefix}_test: line %ld: expected %d numbers\n", k + 1,
                    ${PREFIX}_N);
            exit(2);
        }
        k++;
    }
    return k;
}

int main(int argc, char **argv)
{
    FILE *f = stdin;
    long k, ns;
    int bench = 0, i;
    if (argc > 1 && strcmp(argv[1], "--bench") == 0) {
        bench = 1;
        argv++;
        argc--;
    }
    if (argc > 1 && strcmp(argv[1], "-") != 0) {
        f = fopen(argv[1], "r");
        if (!f) {
            perror(argv[1]);
            return 2;
        }
    }
    ns = read_states(f);
    if (f != stdin)
        fclose(f);
    if (bench) {
        long reps = argc > 2 ? atol(argv[2]) : 200, r;
        volatile double sink = 0.0;
        double u[${PREFIX}_M], secs;
        clock_t t0;
        if (ns == 0 || reps <= 0) {
            fprintf(stderr, "${prefix}_test: nothing to time\n");
            return 2;
        }
        t0 = clock();
        for (r = 0; r < reps; r++)
            for (k = 0; k < ns; k++) {
                ${prefix}_control(states[k], u);
                sink += u[0];
            }
        secs = (double)(clock() - t0) / CLOCKS_PER_SEC;
        printf("%.3f ns per call (%ld calls)\n", 1e9 * secs / ((double)reps * ns), reps * ns);
        return 0;
    }
    for (k = 0; k < ns; k++) {
        double u[${PREFIX}_M];
        ${prefix}_info info;
        int st = ${prefix}_control_info(states[k], u, &info);
        printf("%d", st);
        for (i = 0; i < ${PREFIX}_M; i++)
            printf(" %.17g", u[i]);
        for (i = 0; i < ${PREFIX}_M; i++)
            printf(" %d", info.newton_iters[i]);
        for (i = 0; i < ${PREFIX}_M; i++)
            printf(" %d", info.path[i]);
        printf("\n");
    }
    return 0;
}
""")


def _block_c(bt: BlockTables, k: int, single: bool, scheme: str) -> str:
    """Static const tables and the hd_block initializer of block k."""
    p = f"b{k}_"
    n = bt.n
    out = [f"/* block {k + 1}: states {bt.offset + 1}..{bt.offset + n}, input {k + 1}; "
           f"mu = {bt.mu!r}, rho = {bt.rho!r} */"]

    def arr(name, vals, ctype="hd_real"):
        out.append(_arr(p + name, vals, single, ctype))
        return p + name

    V = arr("V", _flat(bt.V))
    Vinv = arr("Vinv", _flat(bt.Vinv))
    lam = arr("lam", bt.lam)
    P = arr("P", _flat(bt.P))
    pi = arr("pi", [t[0] for t in bt.pairs], "int")
    pj = arr("pj", [t[1] for t in bt.pairs], "int")
    ph = arr("ph", [t[2] for t in bt.pairs])
    php = arr("php", [t[3] for t in bt.pairs])
    pe = arr("pe", [t[4] for t in bt.pairs])
    K = arr("K", bt.K)
    K0 = arr("K0", bt.K0)
    null = "(const hd_real *)0"
    cons = dict(a=null, mcr=null, mci=null, rr=null, ri=null, kr=null, ki=null, wl=null,
                lq=null, gq=null, cr=null, ci=null, qkr=null, qki=null)
    nq, kr_zero, nmodes = 0, 1, 0
    scal = dict(lam_max=0.0, log_coef=0.0, rho_mu=0.0, mus_switch=0.0)
    if scheme == "consistent":
        cons["a"] = arr("a", bt.a)
        cons["mcr"] = arr("mcr", [v.real for v in _flat(bt.Mc)])
        cons["mci"] = arr("mci", [v.imag for v in _flat(bt.Mc)])
        cons["rr"] = arr("rr", [v.real for v in _flat(bt.R)])
        cons["ri"] = arr("ri", [v.imag for v in _flat(bt.R)])
        cons["kr"] = arr("kr", [v.real for v in bt.k])
        cons["ki"] = arr("ki", [v.imag for v in bt.k])
        cons["wl"] = arr("wl", bt.wl)
        kr_zero = int(all(v.real == 0.0 for v in bt.k))
        scal = dict(lam_max=bt.lam_max, log_coef=bt.log_coef, rho_mu=bt.rho_mu,
                    mus_switch=bt.mus_switch_single if single else bt.mus_switch)
        if bt.has_quad:
            nq = len(bt.tq)
            cons["lq"] = arr("lq", [t / bt.tau for t in bt.tq])  # node times t_j / nh
            cons["gq"] = arr("gq", bt.gq)
            nmodes = len(bt.modes)
            cons["cr"] = arr("cr", [v for md in bt.modes for v in md[2]])
            cons["ci"] = arr("ci", [v for md in bt.modes for v in md[3]])
            cons["qkr"] = arr("qkr", [md[0] for md in bt.modes])
            cons["qki"] = arr("qki", [md[1] for md in bt.modes])
    L = lambda v: _lit(v, single)  # noqa: E731
    init = (
        f"    {{{n}, {bt.offset}, {int(bt.v_identity)}, {bt.npairs}, {nq}, {kr_zero}, {nmodes},\n"
        f"     {V}, {Vinv}, {lam}, {P},\n"
        f"     {pi}, {pj}, {ph}, {php}, {pe},\n"
        f"     {L(bt.alpha)}, {L(bt.beta)},\n"
        f"     {K}, {K0},\n"
        f"     {cons['a']}, {cons['mcr']}, {cons['mci']}, {cons['rr']}, {cons['ri']},\n"
        f"     {cons['kr']}, {cons['ki']}, {cons['wl']},\n"
        f"     {L(scal['lam_max'])}, {L(bt.mu)}, {L(bt.rho)}, {L(scal['log_coef'])}, "
        f"{L(scal['rho_mu'])}, {L(scal['mus_switch'])},\n"
        f"     {cons['lq']}, {cons['gq']}, {cons['cr']}, {cons['ci']}, {cons['qkr']}, "
        f"{cons['qki']}}}"
    )
    return "\n".join(out), init


def _fmt_num(v: float) -> str:
    return repr(float(v))


def generate(pt: PlantTables, prefix: str, scheme: str = "consistent",
             precision: str = "double", source: str = "a design") -> Generated:
    """The four files of the export (NAME.h, NAME.c, NAME_test.c, README.md)."""
    from .. import __version__
    from .readme import readme_text

    check_prefix(prefix)
    check_options(scheme, precision)
    public = prefix
    prefix = _P0  # built with the placeholder, then _namespace
    single = precision == "single"
    PREFIX = prefix.upper()
    law = ("the consistent control u_k = K~_h(||x_k||_d) x_k (reduced consistent scheme)"
           if scheme == "consistent" else
           "the explicit scheme u_k = u(x_k) (homogeneous feedback held over the sample)")
    what = f"{scheme} sampled-time homogeneous controller, {pt.n} states, {pt.m} input(s)"
    status_defs = "\n".join(
        f"#define {PREFIX}_{nm} {v} /* {desc}; u: {uu} */" for v, nm, desc, uu in STATUS
    )
    path_defs = "\n".join(f"#define {PREFIX}_PATH_{nm} {v} /* {desc} */" for v, nm, desc in PATHS)
    common = dict(prefix=prefix, PREFIX=PREFIX, version=__version__, source=source, n=pt.n,
                  m=pt.m, h=_fmt_num(pt.h), maxit=MAX_NEWTON, what=what, law=law)
    header = _HEADER.substitute(common, status_defs=status_defs, path_defs=path_defs)

    nmax = max(b.n for b in pt.blocks)
    pmax = max(b.npairs for b in pt.blocks)
    qmax = max([len(b.tq) for b in pt.blocks if b.has_quad] + [1])
    fn = (lambda nm: nm + "f") if single else (lambda nm: nm)
    if single:
        consts = dict(tol="2.4e-7f", acc="3e-4f", pad="1e-5f", tmax="-3.0e38f", clip="88.0f",
                      sigmax="80.0f", tiny="1.17549435e-38f", margin="1e-4f", tiny_angle="1.2e-4f",
                      single_note=" (float tables and arithmetic; the input scaling "
                      "max|x_i|, ln max|x_i|, the linear term and the final exponential "
                      "scale of u in double, as u and x may lie outside the float range)")
    else:
        nc = newton_constants()
        consts = dict(tol=repr(nc["tol"]), acc=repr(nc["accept"]), pad=repr(nc["pad"]),
                      tmax="700.0", clip="709.0",
                      sigmax="600.0", tiny="2.2250738585072014e-308", margin="1e-9",
                      tiny_angle="7.4e-9", single_note="")
    if pt.multi:
        design_line = ("Multi-input plant in the block form of Assumption 2: blocks of sizes "
                       + ", ".join(str(b.n) for b in pt.blocks)
                       + "; input i is computed from block i's states only.")
    else:
        b0 = pt.blocks[0]
        design_line = f"Single-input design: mu = {b0.mu!r}, rho = {b0.rho!r}."
    head = _SOURCE_HEAD.substitute(
        common, real="float" if single else "double", nmax=nmax, pmax=pmax, qmax=qmax,
        fexp=fn("exp"), flog=fn("log"), flog1p=fn("log1p"), fexpm1=fn("expm1"),
        fcos=fn("cos"), fsin=fn("sin"), ffabs=fn("fabs"), fcopysign=fn("copysign"),
        design_line=design_line, **consts,
    )
    path_macros = "\n".join(f"#define HD_PATH_{nm} {PREFIX}_PATH_{nm}" for _, nm, _ in PATHS)
    parts, inits = [], []
    for k, bt in enumerate(pt.blocks):
        txt, init = _block_c(bt, k, single, scheme)
        parts.append(txt)
        inits.append(init)
    blocks_c = "\n\n".join(parts) + (
        f"\n\nstatic const hd_block hd_blocks[{pt.m}] = {{\n" + ",\n".join(inits) + "\n};\n"
    )
    body = (_CONSISTENT if scheme == "consistent" else _EXPLICIT).substitute(common)
    source_c = (head + "\n" + path_macros + "\n\n" + blocks_c + body
                + _ENTRY.substitute(common))
    harness = _HARNESS.substitute(common)
    files = {
        f"{public}.h": _namespace(header, public),
        f"{public}.c": _namespace(source_c, public),
        f"{public}_test.c": _namespace(harness, public),
    }
    files["README.md"] = readme_text(pt, public, scheme, precision, source)
    return Generated(prefix=public, scheme=scheme, precision=precision, files=files,
                     n=pt.n, m=pt.m)
