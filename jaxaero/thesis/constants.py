"""Constants of the thesis defined once: the QSF variants of Section 3.2 and their integral gains.

Zifei Jiang, *Nonlinear Control of Aerial Manipulators*, PhD thesis, University of Alberta.

The three full-system QSF controllers of Section 3.2 carry one name each, everywhere (code, command
line, result files):

========  ===========================================  ===================
name      design                                       ``(integral, drag)``
========  ===========================================  ===================
``QSF_0`` integral action + rotor-drag compensation    ``(True, True)``
``QSF_1`` rotor-drag compensation                      ``(False, True)``
``QSF_2`` designed without rotor drag                  ``(False, False)``
========  ===========================================  ===================
"""

from __future__ import annotations

from typing import Sequence

__all__ = ["QSF_VARIANTS", "K_SIGMA_STAB", "K_SIGMA_TRACK", "variant_flags", "check_variant"]

QSF_VARIANTS = ("QSF_0", "QSF_1", "QSF_2")

#: integral gains ``K_sigma`` of (3.47), ``v = y_d^(r) - K z~ - K_sigma sigma``: set-point stabilisation
#: (Section 3.2.1) and figure-8 tracking (Section 3.2.2), as printed
K_SIGMA_STAB = (2.0, 2.0, 0.5, 0.5)
K_SIGMA_TRACK = (500.0, 500.0, 30.0, 30.0)

_FLAGS = {"QSF_0": (True, True), "QSF_1": (False, True), "QSF_2": (False, False)}


def check_variant(name: str, allowed: Sequence[str] = QSF_VARIANTS) -> str:
    """``name`` if it is one of ``allowed``; ``ValueError`` naming the allowed names otherwise."""
    if name not in allowed:
        raise ValueError(f"variant = {name!r} is invalid: must be one of {', '.join(allowed)}")
    return name


def variant_flags(name: str) -> tuple[bool, bool]:
    """``(integral, drag)`` of a Section 3.2 QSF variant."""
    return _FLAGS[check_variant(name)]
