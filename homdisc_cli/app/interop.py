"""homdisc controllers as python-control systems (the optional extra ``homdisc[control]``).

:func:`to_control` wraps a design as a static nonlinear input/output system of
python-control whose inputs are the plant's states ``x1..xn`` and whose outputs are the
inputs ``u1..um``: the continuous homogeneous controller u(x) (Theorem 3 of the paper,
``h=None``), or a sampled-time scheme with ``dt = h`` (by default the consistent control
of equation (22)). It can then be closed around a plant with ``control.interconnect`` and
simulated with ``control.input_output_response``; with the plant discretized by
``control.c2d(plant, h, "zoh")`` the discrete loop is the sampled-data loop that
``homdisc simulate`` runs.

The other direction, python-control plants into homdisc, is :func:`homdisc_cli.synthesis.design`
with a ``StateSpace`` (continuous time only: see :func:`homdisc_cli.core.linalg.state_space`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import DesignError, MissingExtraError

__all__ = ["to_control", "CONTROL_SCHEMES"]

#: the schemes :func:`to_control` can wrap for h > 0: static state feedback (the ``full``
#: scheme emits n inputs computed at a block's first sample and needs a state)
CONTROL_SCHEMES = ("consistent", "explicit", "semi_implicit")


def _control_module():
    try:
        import control
    except ImportError as exc:  # pragma: no cover - the extra is in dev
        raise MissingExtraError(
            "to_control needs python-control: pip install 'homdisc[control]'"
        ) from exc
    return control


def to_control(design: Any, h: float | None = None, scheme: str = "consistent",
               name: str = "homdisc") -> Any:
    """The homdisc controller as a python-control ``NonlinearIOSystem``.

    Parameters
    ----------
    design : Design or MultiDesign
        A design (:func:`homdisc_cli.synthesis.design`, :func:`homdisc_cli.design_controller` or
        :func:`homdisc_cli.design_blocks`).
    h : float, optional
        Sampling period. None: the continuous controller u(x) (a continuous-time system,
        dt = 0). A number: the sampled-time ``scheme`` as a discrete-time system with
        dt = h (its output at step k is u_k, held by the plant's zero-order hold).
    scheme : str, optional
        For h > 0: ``consistent`` (default), ``explicit`` or ``semi_implicit``.
    name : str, optional
        The system's name in python-control.

    Returns
    -------
    control.NonlinearIOSystem
        A static system (no states), inputs ``x1..xn``, outputs ``u1..um``.

    Raises
    ------
    DesignError
        h not a positive number, or a scheme that is not static state feedback.
    MissingExtraError
        python-control is not installed.

    Examples
    --------
    >>> import numpy as np, control as ct, homdisc_cli as hd
    >>> d = hd.design("configs/paper_si_ft.yaml")
    >>> ctrl = hd.to_control(d, h=0.05)
    >>> plant = ct.c2d(ct.ss(d.A, d.B, np.eye(3), 0), 0.05)
    >>> plant = ct.ss(plant, inputs="u1", outputs=["x1", "x2", "x3"], name="plant")
    >>> loop = ct.interconnect([plant, ctrl], inplist=[], outlist=["x1", "x2", "x3"])
    >>> r = ct.input_output_response(loop, np.arange(161) * 0.05, 0, X0=[1, -1, 0])
    >>> bool(np.all(r.outputs[:, -1] == 0) or np.max(np.abs(r.outputs[:, -1])) < 1e-300)
    True
    """
    ct = _control_module()
    n, m = int(design.n), int(design.m)
    multi = hasattr(design, "designs")
    if h is None:
        if multi:
            from ..schemes.multi import MultiContinuous

            fn = MultiContinuous(design).continuous
        else:
            from ..core.control import continuous_control1

            def fn(x):
                return continuous_control1(design, x)

        dt = 0
    else:
        h = float(h)
        if not (np.isfinite(h) and h > 0):
            raise DesignError(f"h: the sampling period must be a positive number (got {h})")
        if scheme not in CONTROL_SCHEMES:
            raise DesignError(
                f"scheme: to_control wraps static state feedback, one of "
                f"{', '.join(CONTROL_SCHEMES)} (got {scheme!r}; the full scheme applies n "
                "inputs computed at a block's first sample and needs a state)")
        if multi:
            from ..schemes.multi import make_multi_scheme

            sc = make_multi_scheme(scheme, design, h)
        else:
            from ..schemes.sampling import make_scheme

            sc = make_scheme(scheme, design, h)
        fn = sc.control
        dt = h

    def outfcn(t, x, u, params):
        return np.asarray(fn(np.asarray(u, dtype=float).reshape(n)), dtype=float).reshape(m)

    return ct.nlsys(None, outfcn, inputs=[f"x{i + 1}" for i in range(n)],
                    outputs=[f"u{j + 1}" for j in range(m)], dt=dt, name=name)
