"""The certificate of a multi-input plant (Corollary 4): every block's certificate, and the
verdict that the per-block consistent scheme is a consistent discretization when every block
holds and all μ_i share a sign. Numeric, no I/O."""

from __future__ import annotations

from ..errors import HomdiscError
from ..synthesis.multi import MultiDesign, same_sign
from .driver import certify_design

__all__ = ["certify_blocks", "mimo_certificate"]


def certify_blocks(md: MultiDesign, h: float | None = None, **kwargs) -> list:
    """Certificate of every block (Corollary 4, the reduced multi-input scheme).

    The MIMO consistent scheme is a consistent discretization when every block's
    certificate holds and all μ_i have the same sign (:func:`mimo_certificate`).

    Parameters
    ----------
    md : MultiDesign
    h : float, optional
        Sampling period (for ``radius_at_h``).
    **kwargs
        Passed to ``certify.certify_design`` for every block.

    Returns
    -------
    list of certify.Certificate
        One per block.

    Raises
    ------
    HomdiscError
        Prefixed with ``block i:``.
    """
    out = []
    for i, d in enumerate(md.designs):
        try:
            out.append(certify_design(d, h=h, **kwargs))
        except HomdiscError as exc:
            raise type(exc)(f"block {i + 1}: {exc}") from exc
    return out


def mimo_certificate(md: MultiDesign, certs) -> dict:
    """JSON-ready MIMO certificate.

    Parameters
    ----------
    md : MultiDesign
    certs : list of certify.Certificate
        One per block.

    Returns
    -------
    dict
        Per-block certificates (``blocks``, each the block's ``Certificate.to_dict()`` +
        ``index``, ``size``, ``mu``, ``rho``) and the verdict of the multi-input corollary
        (``holds`` = every block holds and the μ_i share a sign).
    """
    blocks = []
    for i, (d, c) in enumerate(zip(md.designs, certs, strict=True)):
        cd = c.to_dict() if hasattr(c, "to_dict") else dict(c)
        blocks.append({"index": i + 1, "size": md.blocks[i], "mu": d.mu, "rho": d.rho, **cd})
    each = [bool(getattr(c, "holds", False)) for c in certs]
    sign = same_sign(md.mus)
    holds = all(each) and sign
    failing = [i + 1 for i, ok in enumerate(each) if not ok]
    if holds:
        verdict = (
            f"Corollary 4: the consistency condition holds on the grid for "
            f"every block ({md.m} blocks, all mu_i {'< 0' if md.mus[0] < 0 else '> 0'}), so the "
            "per-block consistent scheme is a consistent discretization of the cascade control "
            "on this grid; numerical evidence, not a proof."
        )
    elif not sign:
        verdict = (
            "Corollary 4 does not apply: the mu_i do not all have the same "
            f"sign ({md.mus}); per-block results are reported"
            + (f", and the condition fails for block(s) {failing}." if failing else ".")
        )
    else:
        verdict = (
            f"The consistency condition fails on the grid for block(s) {failing}; Corollary "
            "Corollary 4 gives no consistency for the cascade."
        )
    return {
        "multi_input": True,
        "holds": holds,
        "same_sign": sign,
        "blocks_holding": each,
        "verdict": verdict,
        "blocks": blocks,
    }
