"""What one backend's settings check accepts: :class:`SettingsSpec` (internal).

Its own module so that the registry (:mod:`allocator.backends`, which types the
backend classes' ``settings_spec``) and the settings tables
(:mod:`allocator.backends._settings`, which builds them) share it without importing
each other.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

__all__ = ["Probe", "SettingsSpec"]

#: A trial of settings on a 1-variable problem: what the solver raised, or None.
Probe = Callable[[dict[str, Any]], "BaseException | None"]


class SettingsSpec(NamedTuple):
    """The setting names one backend accepts.

    Parameters
    ----------
    names
        The accepted names, listed in the error message of an unknown one.
    known
        Answers for a name outside ``names`` (HiGHS has advanced options no list
        shows); None: only ``names``.
    probe
        Runs the settings on a 1-variable problem when the solver lists none, and
        returns what it raised (an error naming a setting becomes the
        :class:`~allocator.UnknownSetting`); None: ``names`` decide.
    """

    names: frozenset[str]
    known: Callable[[str], bool] | None = None
    probe: Probe | None = None
