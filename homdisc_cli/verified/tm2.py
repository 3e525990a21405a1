"""Second-order Taylor models over a box, in ball arithmetic (no I/O).

A :class:`TM` stands for a real function f on the box τ ∈ [−1, 1]^m (the box's
normalized offsets from its centre): f(τ) ∈ p(τ) + r for every τ, with
p(τ) = c + Σ_j g_j τ_j + Σ_{i≤j} H_ij τ_i τ_j (coefficients are balls: the value lies in the
ball evaluation of p at τ) and r a ball (the remainder, usually around 0). A model may
also carry linear *noise terms* Σ_l e_l ε_l (:func:`absorb`): ε_l ∈ [−1, 1] are extra
variables that stand for earlier remainders, each fixed by its quantity (ε_l(τ) is the
one value that makes the absorbed model exact), so a later map that cancels an earlier
error (a normalization that removes its radial part, a product of matrices) sees the
cancellation instead of the error's absolute size; a model encloses its function for
every τ and every ε of [−1, 1]^q, in particular for ε(τ). Sums, products
and the few elementary functions the k > 1 prover needs (exp, log, x^{−1/2}) keep the
terms of degree ≤ 2 exactly and move the rest into r, bounded over the box: the excess
width of an enclosure over a box of width w is O(w³) instead of the first-order model's
O(w²). Every operation is an enclosure (the class docstring's inclusion is preserved).
"""

from __future__ import annotations

from flint import arb, arb_mat

_UNIT = arb(0, 1)  # [−1, 1]
_HALF_UNIT = arb(0.5, 0.5)  # [0, 1]


_IDX: dict = {}
_QW: dict = {}


def _idx(m: int):
    """The monomials τ_iτ_j, i ≤ j, in the order of TM.H."""
    out = _IDX.get(m)
    if out is None:
        out = _IDX[m] = [(i, j) for i in range(m) for j in range(i, m)]
        _QW[m] = [_HALF_UNIT if i == j else _UNIT for i, j in out]
    return out


_ZERO = arb(0)


def _pad(e: list, q: int) -> list:
    return e if len(e) >= q else list(e) + [_ZERO] * (q - len(e))


class TM:
    __slots__ = ("c", "g", "H", "e", "r", "_lq")

    def __init__(self, c: arb, g: list, H: list, r: arb, e: list | tuple = ()):
        self.c, self.g, self.H, self.r = c, g, H, r
        self.e = list(e)  # coefficients of the noise terms ε_0, ε_1, … (linear only)
        # (lin_range, quad_range, noise_range) once computed (c, g, H, e never change)
        self._lq = None

    # ---------------------------------------------------------------- construction
    @staticmethod
    def const(x: arb, m: int) -> TM:
        """The constant x.

        Parameters
        ----------
        x : arb
            The value (a ball).
        m : int
            Number of box variables.
        """
        return TM(arb(x), [arb(0)] * m, [arb(0)] * (m * (m + 1) // 2), arb(0))

    @staticmethod
    def var(c: arb, half: arb, j: int, m: int) -> TM:
        """c + half·τ_j: a box coordinate with centre c and half-width ``half``.

        Parameters
        ----------
        c : arb
            Centre.
        half : arb
            Half-width (the coordinate ranges over c ± half as τ_j ranges over [−1, 1]).
        j : int
            Index of the variable.
        m : int
            Number of box variables.
        """
        g = [arb(0)] * m
        g[j] = arb(half)
        return TM(arb(c), g, [arb(0)] * (m * (m + 1) // 2), arb(0))

    @property
    def m(self) -> int:
        return len(self.g)

    # ---------------------------------------------------------------- bounds
    def lin_range(self) -> arb:
        acc = arb(0)
        for x in self.g:
            acc += x * _UNIT
        return acc

    def quad_range(self) -> arb:
        m = self.m
        if m not in _QW:
            _idx(m)
        acc = arb(0)
        for x, wt in zip(self.H, _QW[m], strict=True):
            acc += x * wt
        return acc

    def noise_range(self) -> arb:
        acc = arb(0)
        for x in self.e:
            acc += x * _UNIT
        return acc

    def _ranges(self) -> tuple[arb, arb, arb]:
        if self._lq is None:
            self._lq = (self.lin_range(), self.quad_range(), self.noise_range())
        return self._lq

    def poly_range(self) -> arb:
        """A ball containing the polynomial and noise part over the box."""
        L, Q, N = self._ranges()
        return self.c + L + Q + N

    def range(self) -> arb:
        """A ball containing f over the whole box."""
        return self.poly_range() + self.r

    def eval(self, tau: list) -> arb:
        """A ball containing f(τ) at one point τ of the box (the noise terms over all of
        their range).

        Parameters
        ----------
        tau : list of arb
            The point (balls or numbers in [−1, 1]).
        """
        acc = self.c + self.r + self._ranges()[2]
        for x, t in zip(self.g, tau, strict=True):
            acc += x * t
        for (i, j), x in zip(_idx(self.m), self.H, strict=True):
            acc += x * tau[i] * tau[j]
        return acc

    def dev(self) -> TM:
        """f − c (the model without its constant term)."""
        return TM(arb(0), self.g, self.H, self.r, self.e)

    # ---------------------------------------------------------------- arithmetic
    def __add__(self, o):
        if isinstance(o, TM):
            q = max(len(self.e), len(o.e))
            return TM(self.c + o.c, [a + b for a, b in zip(self.g, o.g, strict=True)],
                      [a + b for a, b in zip(self.H, o.H, strict=True)], self.r + o.r,
                      [a + b for a, b in zip(_pad(self.e, q), _pad(o.e, q), strict=True)])
        return TM(self.c + o, self.g, self.H, self.r, self.e)

    __radd__ = __add__

    def __neg__(self):
        return TM(-self.c, [-a for a in self.g], [-a for a in self.H], -self.r,
                  [-a for a in self.e])

    def __sub__(self, o):
        return self + (-o)

    def __rsub__(self, o):
        return (-self) + o

    def scale(self, a: arb) -> TM:
        """a·f for a number a.

        Parameters
        ----------
        a : arb
            The factor (a ball: the result holds for every member).
        """
        return TM(self.c * a, [x * a for x in self.g], [x * a for x in self.H], self.r * a,
                  [x * a for x in self.e])

    def __mul__(self, o):
        if not isinstance(o, TM):
            return self.scale(o)
        m = self.m
        c1, g1, H1, c2, g2, H2 = self.c, self.g, self.H, o.c, o.g, o.H
        c = c1 * c2
        g = [c1 * b + c2 * a for a, b in zip(g1, g2, strict=True)]
        H = []
        for k, (i, j) in enumerate(_idx(m)):
            h = c1 * H2[k] + c2 * H1[k] + g1[i] * g2[j]
            if i != j:
                h += g1[j] * g2[i]
            H.append(h)
        q = max(len(self.e), len(o.e))
        e1, e2 = _pad(self.e, q), _pad(o.e, q)
        e = [c1 * b + c2 * a for a, b in zip(e1, e2, strict=True)]
        L1, Q1, N1 = self._ranges()
        L2, Q2, N2 = o._ranges()
        # the degree 3 and 4 terms over the box, and every product with a noise term
        high = L1 * Q2 + Q1 * L2 + Q1 * Q2 + (L1 + Q1 + N1) * N2 + N1 * (L2 + Q2)
        P1, P2 = c1 + L1 + Q1 + N1, c2 + L2 + Q2 + N2
        r = high + P1 * o.r + P2 * self.r + self.r * o.r
        return TM(c, g, H, r, e)

    __rmul__ = __mul__

    def sq(self) -> TM:
        return self * self

    # ---------------------------------------------------------------- functions
    def apply(self, f, d3_range) -> TM | None:
        """φ(self) by Taylor's theorem at the midpoint c_m of the constant term with the
        Lagrange remainder, φ(c_m + d) = φ(c_m) + φ'(c_m)d + φ''(c_m)d²/2 + φ‴(ξ)d³/6
        (d = self − c_m, ξ in c_m + the range of d).

        Parameters
        ----------
        f : callable
            ``f(c_m)`` returns the balls (φ, φ', φ'') at the point c_m.
        d3_range : callable
            ``d3_range(ball)`` returns a ball ⊇ φ‴ over the ball, or None.
        """
        cm = arb(self.c.mid())
        d = TM(self.c - cm, self.g, self.H, self.r, self.e)
        D = d.range().union(arb(0))  # ∋ d(τ) and 0, so cm + D ∋ ξ
        d3 = d3_range(cm + D)
        if d3 is None or not d3.is_finite():
            return None
        d0, d1, d2 = f(cm)
        out = d.scale(d1) + d.sq().scale(d2 * arb(0.5)) + d0
        out.r = out.r + d3 * D * D * D / 6
        return out

    def exp(self) -> TM | None:
        def f(x):
            e = x.exp()
            return e, e, e
        return self.apply(f, lambda b: b.exp())

    def log(self) -> TM | None:
        def f(x):
            i = arb(1) / x
            return x.log(), i, -i * i

        def d3(b):
            return (arb(2) / (b * b * b)) if b > 0 else None
        if not arb(self.c.mid()) > 0:
            return None
        return self.apply(f, d3)

    def log_approx(self) -> TM | None:
        """The degree-2 Taylor polynomial of ln at the midpoint of the constant term, of
        the polynomial part, no remainder: an approximation only (for the Newton steps of
        an estimate whose accuracy the proof does not use)."""
        cm = arb(self.c.mid())
        if not cm > 0:
            return None
        i = arb(1) / cm
        d = TM(self.c - cm, self.g, self.H, arb(0), self.e)
        out = d.scale(i) + d.sq().scale(-i * i * arb(0.5)) + cm.log()
        out.r = arb(0)
        return out

    def rsqrt(self) -> TM | None:
        """self^{−1/2}."""
        def f(x):
            s = x.rsqrt()
            i = arb(1) / x
            return s, s * i * arb(-0.5), s * i * i * arb(0.75)

        def d3(b):
            if not b > 0:
                return None
            i = arb(1) / b
            return b.rsqrt() * i * i * i * arb(-1.875)
        if not arb(self.c.mid()) > 0:
            return None
        return self.apply(f, d3)

    def weights(self) -> list[float]:
        """|∂f/∂τ_j| + the quadratic terms in τ_j (over the box, upper bounds): how much of
        the spread of f comes from each box dimension (to choose a split; the noise terms
        are not dimensions of the box)."""
        m = self.m
        w = [float(abs(x).upper()) for x in self.g]
        for (i, j), x in zip(_idx(m), self.H, strict=True):
            a = float(abs(x).upper())
            w[i] += a
            if j != i:
                w[j] += a
        return w


def matvec(M, v: list) -> list:
    """A fixed matrix times a vector of Taylor models.

    Parameters
    ----------
    M : arb_mat
        The matrix (balls).
    v : list of TM
        The vector.
    """
    # one ball-matrix product for all coefficients (rows: the models of v; columns:
    # c, g, H, r) instead of n² scalings and sums of models: the same enclosure
    m = v[0].m
    nq = max(len(x.e) for x in v)
    rows = [[x.c, *x.g, *x.H, *_pad(x.e, nq), x.r] for x in v]
    C = M * arb_mat(rows)
    K = C.ncols()
    q = m * (m + 1) // 2
    out = []
    for i in range(M.nrows()):
        e = [C[i, j] for j in range(K)]
        out.append(TM(e[0], e[1:1 + m], e[1 + m:1 + m + q], e[K - 1], e[1 + m + q:K - 1]))
    return out


def absorb(v: list, start: int) -> tuple[list, int]:
    """The models of ``v`` with each remainder r_i turned into a new noise term: the
    midpoint of r_i joins the constant, and a fresh variable ε_{start+i} ∈ [−1, 1] with
    the coefficient rad(r_i) replaces the radius (ε_{start+i}(τ) is the value that makes
    component i exact). Later maps then keep the cancellations between these errors.

    Parameters
    ----------
    v : list of TM
        The vector (its models may use noise terms below ``start`` only).
    start : int
        The index of the first fresh noise term.

    Returns
    -------
    tuple
        (list of TM, int): the vector, and the next free index.
    """
    out = []
    for i, x in enumerate(v):
        if len(x.e) > start:
            raise ValueError("a noise term at or above the first fresh index")
        rad = arb(x.r.rad())
        if rad == 0:
            out.append(x)
            continue
        e = list(_pad(x.e, start + i + 1))
        e[start + i] = rad
        out.append(TM(x.c + arb(x.r.mid()), x.g, x.H, arb(0), e))
    return out, start + len(v)


def dot(a: list, b: list) -> TM:
    """Σ_i a_i b_i for vectors of Taylor models.

    Parameters
    ----------
    a, b : list of TM
        The vectors (same length).
    """
    acc = a[0] * b[0]
    for x, y in zip(a[1:], b[1:], strict=True):
        acc = acc + x * y
    return acc


def quad_form(P, v: list) -> TM:
    """vᵀPv.

    Parameters
    ----------
    P : arb_mat
        A fixed symmetric matrix (balls).
    v : list of TM
        The vector.
    """
    return dot(v, matvec(P, v))
