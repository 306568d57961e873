"""The bases of the project's exceptions and warnings.

Every exception the project raises derives from :class:`BikefmuError`, and keeps the builtin
base that says what kind of error it is (``ValueError`` for a bad value, ``OSError`` for a
failed write, ...), so ``except BikefmuError`` catches everything the project raises and
``except ValueError`` still works.  Every warning derives from :class:`BikefmuWarning`.  An
interrupt that stops a run and carries what it did (Ctrl-C) derives from
:class:`BikefmuInterrupt`, a ``KeyboardInterrupt``: not an ``Exception``, so that no
``except Exception`` swallows it.
"""


class BikefmuError(Exception):
    """Base of every exception of the project."""


class BikefmuWarning(UserWarning):
    """Base of every warning of the project."""


class BikefmuInterrupt(KeyboardInterrupt):
    """Base of the project's interrupts (a run stopped by Ctrl-C, with its partial results)."""
