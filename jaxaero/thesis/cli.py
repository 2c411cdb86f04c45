"""The reproduction layer's commands: ``jaxaero mc | roa | tune | identify | reproduce``.

Each registers into the one ``jaxaero`` command tree (:mod:`jaxaero.cli`). Long work shows a progress
bar (``--no-progress`` turns it off where offered); results are written atomically
(:mod:`jaxaero.io`); bad arguments raise ``ValueError`` naming the option, which the command prints
as one line with exit status 2.
"""

from __future__ import annotations

import argparse


from jaxaero.thesis.cli_reproduce import REPRODUCE_TARGETS, add_reproduce
from jaxaero.thesis.cli_studies import add_studies
from jaxaero.thesis.cli_tune import add_identify, add_tune

__all__ = ["register", "REPRODUCE_TARGETS"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``mc``, ``roa``, ``tune``, ``identify`` and ``reproduce`` to the ``jaxaero`` command tree."""
    add_studies(sub)
    add_tune(sub)
    add_identify(sub)
    add_reproduce(sub)
