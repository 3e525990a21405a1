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

import functools
import keyword
import re
import textwrap
from dataclasses import dataclass
from importlib import resources
from string import Template

import numpy as np

from .. import registry
from ..core import constants
from ..core.flow import TAYLOR_TERMS
from ..errors import DesignError, SpecError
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

#: status codes of NAME_control (value, macro suffix, meaning, what u holds); ASCII, as
#: they go into C comments
STATUS = (
    (0, "OK", "success", "the control"),
    (1, "ERR_NONFINITE", "some x_i is NaN or infinite",
     "u = 0 (the norm of such a state is undefined; the function keeps no state, so it "
     "cannot return a previous value: hold or saturate in the caller)"),
    (2, "ERR_NEWTON", f"the norm's Newton iteration hit the cap of {MAX_NEWTON} iterations "
     "without meeting its stopping rule (never observed)",
     "u from the last iterate, which lies inside the Theorem 1 bracket: usable, but check"),
    (3, "ERR_OVERFLOW", "x is finite but a component of u is not representable (|u| beyond "
     "the double range, e.g. the explicit scheme with mu > 0 at ||x|| ~ 1e300)",
     "u = 0"),
)

#: values of info->path[i] (which formula computed u_i)
PATHS = (
    (0, "ZERO", "x_i = 0 (u_i = 0)"),
    (1, "DIRECT", "direct formula"),
    (2, "QUAD", "quadrature form (far from the time scale of h)"),
    (3, "REACHED", "the continuous loop reaches the origin within nh (mu < 0): "
     "u = -e_n' W_h^-1 A_h^n x"),
    (4, "SCALED", "direct formula, log-scaled (|sigma| huge)"),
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
    naming the rule otherwise.

    Parameters
    ----------
    prefix : str
        The prefix asked for.
    """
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
    """SpecError naming the valid values unless scheme and precision are known.

    Parameters
    ----------
    scheme : str
        The exported scheme.
    precision : str
        The working precision.
    """
    registry.check_name(scheme, EXPORT_SCHEMES, "export scheme", "--scheme")
    registry.check_name(precision, PRECISIONS, "precision", "--precision")


def default_prefix(name: str | None) -> str:
    """The spec name made a C identifier (``paper-si-ft`` -> ``paper_si_ft``).

    Parameters
    ----------
    name : str or None
        The spec's name.
    """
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
        raise DesignError("a table of the exported controller is NaN (the design or h is "
                          "outside double precision)")
    if v in (float("inf"), float("-inf")):
        return ("-" if v < 0 else "") + "HUGE_VAL"
    if single:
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
#: the C text lives in ``templates/`` (package data), one file per section; codegen fills
#: the ``${name}`` fields with :class:`string.Template` (no template engine dependency)
TEMPLATES = ("header.h.tmpl", "source_head.c.tmpl", "wide_double.c.tmpl",
             "wide_single.c.tmpl", "norm.c.tmpl", "consistent.c.tmpl",
             "explicit.c.tmpl", "entry.c.tmpl", "harness.c.tmpl")


def template(name: str) -> Template:
    """The template file ``name`` of ``homdisc_cli/export/templates`` (read through
    :mod:`importlib.resources`, so that it works from a wheel as from a source tree)."""
    if name not in TEMPLATES:
        raise ValueError(f"unknown export template {name!r}")
    return Template(_template_text(name))


#: the line of ``wide_*.c.tmpl`` after which only the consistent scheme's helpers follow
WIDE_CONSISTENT_ONLY = "/* --- consistent scheme only"


def _wide_section(precision: str, scheme: str) -> str:
    """The numbers of the double interface in the working precision (``wide_*.c.tmpl``);
    the explicit scheme gets only the helpers it calls (no unused static function)."""
    # the range guards of the float numbers come from the Python constants, as every guard
    text = template(f"wide_{precision}.c.tmpl").substitute(
        wide_exp_limit=repr(float(constants.WIDE_EXP_LIMIT)),
        wide_exp2_beyond=str(int(constants.WIDE_EXP2_BEYOND)))
    if scheme != "consistent":
        text = text[:text.index(WIDE_CONSISTENT_ONLY)].rstrip("\n") + "\n"
    return text


@functools.cache
def _template_text(name: str) -> str:
    return (resources.files(__package__) / "templates" / name).read_text(encoding="ascii")


def _c_text(text: str) -> str:
    """Text placed in a generated C comment: ASCII only (a non-ASCII character becomes its
    backslash escape), unable to close the comment or to open a nested one."""
    text = text.encode("ascii", "backslashreplace").decode("ascii")
    return text.replace("*/", "* /").replace("/*", "/ *")


def _comment(text: str, width: int = 88) -> str:
    """``text`` as a C block comment wrapped to ``width`` columns (ASCII, see _c_text)."""
    lines = textwrap.wrap(_c_text(text), width - 3) or [""]
    return "/* " + "\n * ".join(lines) + " */"


#: the constants of the generated code per working precision. Double: the values of the
#: Python core (homdisc_cli.core.constants; Newton constants via tables.newton_constants).
#: Single: the float counterparts (float eps 1.19e-7, exp overflow above ln(FLT_MAX) = 88.7);
#: TMAX below -FLT_MAX means every exponential sum is evaluated scaled by its largest term.
#: margin: relative margin of the switch tests made on the bracket;.
_SWITCH_MARGIN = {"double": 1e-9, "single": 1e-4}
_SINGLE = dict(tol=2.4e-7, accept=3e-4, pad=1e-5, tmax=-3.0e38, clip=88.0, sigmax=80.0,
               tiny=float(np.finfo(np.float32).tiny))


def _precision_constants(single: bool) -> dict:
    if single:
        c = dict(_SINGLE)
    else:
        nc = newton_constants()
        c = dict(tol=nc["tol"], accept=nc["accept"], pad=nc["pad"], tmax=constants.EXP_SUM_MAX,
                 clip=constants.EXP_MAX, sigmax=constants.DILATION_EXP_MAX,
                 tiny=constants.TINY)
    key = "single" if single else "double"
    c.update(margin=_SWITCH_MARGIN[key], log1mexp=constants.LOG1MEXP_SWITCH)
    out = {k: _lit(v, single) for k, v in c.items()}
    out["acc"] = out.pop("accept")
    # double at the interface (x, u are double whatever the working precision)
    out["exp_max_double"] = _lit(constants.EXP_MAX, False)
    out["u_flush"] = _lit(constants.TINY, False)
    return out


def _block_c(bt: BlockTables, k: int, single: bool, scheme: str) -> tuple[str, str]:
    """Static const tables and the designated initializer of block k's hd_block (the
    fields a scheme does not use are left out: zero, null pointers)."""
    p = f"b{k}_"
    n = bt.n
    out = [f"/* block {k + 1}: states {bt.offset + 1}..{bt.offset + n}, input {k + 1}; "
           f"mu = {bt.mu!r}, rho = {bt.rho!r} */"]
    fields: list[tuple[str, str]] = []
    L = functools.partial(_lit, single=single)

    def arr(field, vals, ctype="hd_real"):
        vals = list(vals)
        if vals:  # an empty table stays a null pointer
            out.append(_arr(p + field, vals, single, ctype))
            fields.append((field, p + field))

    def val(field, text):
        fields.append((field, str(text)))

    val("n", n)
    val("offset", bt.offset)
    val("v_identity", int(bt.v_identity))
    val("npairs", bt.npairs)
    arr("V", _flat(bt.V))
    arr("Vinv", _flat(bt.Vinv))
    arr("lam", bt.lam)
    arr("P", _flat(bt.P))
    arr("pair_i", [t[0] for t in bt.pairs], "int")
    arr("pair_j", [t[1] for t in bt.pairs], "int")
    arr("pair_h", [t[2] for t in bt.pairs])
    arr("pair_dh", [t[3] for t in bt.pairs])
    arr("pair_exp", [t[4] for t in bt.pairs])
    val("alpha", L(bt.alpha))
    val("beta", L(bt.beta))
    arr("K", bt.K)
    arr("K0", bt.K0)
    val("mu", L(bt.mu))
    val("rho", L(bt.rho))
    if scheme == "consistent":
        val("rot_re_zero", int(all(v.real == 0.0 for v in bt.k)))
        arr("out_row", bt.a)
        arr("left_re", [v.real for v in _flat(bt.Mc)])
        arr("left_im", [v.imag for v in _flat(bt.Mc)])
        arr("right_re", [v.real for v in _flat(bt.R)])
        arr("right_im", [v.imag for v in _flat(bt.R)])
        arr("rot_re", [v.real for v in bt.k])
        arr("rot_im", [v.imag for v in bt.k])
        arr("lin_row", bt.wl)
        val("taylor_limit", L(bt.taylor_limit))
        if bt.taylor_limit > 0:
            arr("taylor_az", _flat(bt.taylor_az))
        val("lam_max", L(bt.lam_max))
        val("log_coef", L(bt.log_coef))
        val("rho_mu", L(bt.rho_mu))
        val("mus_switch", L(bt.mus_switch_single if single else bt.mus_switch))
        if bt.has_quad:
            val("nnodes", len(bt.tq))
            val("nmodes", len(bt.modes))
            arr("node_frac", [t / bt.tau for t in bt.tq])  # node times t_j / nh
            arr("node_weight", bt.gq)
            arr("mode_re", [v for md in bt.modes for v in md[2]])
            arr("mode_im", [v for md in bt.modes for v in md[3]])
            arr("mode_rate_re", [md[0] for md in bt.modes])
            arr("mode_rate_im", [md[1] for md in bt.modes])
    init = "    {\n" + "".join(f"        .{f} = {v},\n" for f, v in fields) + "    }"
    return "\n".join(out), init


def _fmt_num(v: float) -> str:
    return repr(float(v))


def generate(pt: PlantTables, prefix: str, scheme: str = "consistent",
             precision: str = "double", source: str = "a design") -> Generated:
    """The four files of the export (NAME.h, NAME.c, NAME_test.c, README.md), filled from
    the template files section by section: NAME.h from ``header.h.tmpl``; NAME.c from
    ``source_head.c.tmpl`` (precision, constants, the block struct), the block tables,
    ``norm.c.tmpl`` (the homogeneous norm), ``consistent.c.tmpl`` or ``explicit.c.tmpl``
    (the scheme) and ``entry.c.tmpl`` (the public functions); NAME_test.c from
    ``harness.c.tmpl``.

    Parameters
    ----------
    pt : PlantTables
        The tables of the plant (:func:`homdisc_cli.export.plant_tables`).
    prefix : str
        Prefix of every generated C name.
    scheme : str, optional
        ``consistent`` or ``explicit``.
    precision : str, optional
        ``double`` or ``single``.
    source : str, optional
        What the tables came from, for the comments.
    """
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
        _comment(f"{desc}; u: {uu}") + f"\n#define {PREFIX}_{nm} {v}"
        for v, nm, desc, uu in STATUS
    )
    path_defs = "\n".join(_comment(desc) + f"\n#define {PREFIX}_PATH_{nm} {v}"
                          for v, nm, desc in PATHS)
    common = dict(prefix=prefix, PREFIX=PREFIX, version=__version__, source=_c_text(source),
                  n=pt.n, m=pt.m, h=_fmt_num(pt.h), maxit=MAX_NEWTON, what=what, law=law)
    header = template("header.h.tmpl").substitute(common, status_defs=status_defs,
                                                  path_defs=path_defs)

    nmax = max(b.n for b in pt.blocks)
    pmax = max(b.npairs for b in pt.blocks)
    qmax = max([len(b.tq) for b in pt.blocks if b.has_quad] + [1])
    fn = (lambda nm: nm + "f") if single else (lambda nm: nm)
    single_note = (" (float tables, literals, math functions and arithmetic throughout; "
                   "the double interface is met by exact power-of-two scalings: x is "
                   "scaled by 2^-k before its conversion to float, and u is carried as a "
                   "float and a binary exponent until its conversion to double)"
                   ) if single else ""
    if pt.multi:
        design_line = ("Multi-input plant in the block form of Assumption 2: blocks of sizes "
                       + ", ".join(str(b.n) for b in pt.blocks)
                       + "; input i is computed from block i's states only.")
    else:
        b0 = pt.blocks[0]
        design_line = f"Single-input design: mu = {b0.mu!r}, rho = {b0.rho!r}."
    head = template("source_head.c.tmpl").substitute(
        common, real="float" if single else "double", nmax=nmax, pmax=pmax, qmax=qmax,
        real_literal="v##f" if single else "v",
        taylor_terms=TAYLOR_TERMS,
        fexp=fn("exp"), flog=fn("log"), flog1p=fn("log1p"), fexpm1=fn("expm1"),
        fcos=fn("cos"), fsin=fn("sin"), ffabs=fn("fabs"), fcopysign=fn("copysign"),
        design_line=design_line, single_note=single_note, **_precision_constants(single),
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
    sections = [
        head,
        path_macros + "\n",
        blocks_c,
        _wide_section(precision, scheme),
        template("norm.c.tmpl").substitute(common),
        template(f"{scheme}.c.tmpl").substitute(common),
        template("entry.c.tmpl").substitute(common),
    ]
    source_c = "\n".join(sections)
    harness = template("harness.c.tmpl").substitute(common)
    files = {
        f"{public}.h": _namespace(header, public),
        f"{public}.c": _namespace(source_c, public),
        f"{public}_test.c": _namespace(harness, public),
    }
    files["README.md"] = readme_text(pt, public, scheme, precision, source)
    return Generated(prefix=public, scheme=scheme, precision=precision, files=files,
                     n=pt.n, m=pt.m)
