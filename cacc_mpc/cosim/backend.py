"""SUMO itself: finding it, checking its version, starting and closing the in-process libsumo.

The co-simulation runs SUMO in this process through ``libsumo`` (the same API as TraCI, without
the socket: microseconds a call instead of a millisecond). Every failure to get there is a
one-line :class:`~cacc_mpc.errors.SimulationError` saying what to do:

- SUMO not installed: install the ``sumo`` extra, ``pip install "cacc-mpc[sumo]"``;
- a SUMO of another version than :data:`SUMO_VERSION` (the tests, the cross-check numbers and
  the pitfalls handled here were measured on that one);
- SUMO refusing its input (a network that does not parse, a route file it rejects): its own
  message, first line.
"""

from __future__ import annotations

import contextlib
import io
import shutil
from pathlib import Path
from types import ModuleType
from typing import Any

from ..errors import SimulationError

SUMO_VERSION = "1.28.0"
"""The SUMO release the co-simulation is written and tested against (the ``sumo`` extra pins it)."""
INSTALL_HINT = 'install the sumo extra: pip install "cacc-mpc[sumo]"'


def load_libsumo() -> ModuleType:
    """The ``libsumo`` module, checked for :data:`SUMO_VERSION` (else a :class:`SimulationError`).

    libsumo prints a warning about pyarrow's version on import (it is built against another
    Arrow, which the co-simulation does not use): that print is swallowed here."""
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            import libsumo
    except ImportError as err:
        raise SimulationError(f"SUMO is not installed ({err}): {INSTALL_HINT}") from None
    check_version(installed_version(libsumo))
    return libsumo


def installed_version(libsumo: Any) -> str:
    """The release libsumo reports, e.g. ``"1.28.0"`` (from ``(api, "SUMO 1.28.0")``)."""
    return str(libsumo.getVersion()[1]).replace("SUMO", "").strip()


def check_version(version: str) -> None:
    """A :class:`SimulationError` unless ``version`` is :data:`SUMO_VERSION`."""
    if version != SUMO_VERSION:
        raise SimulationError(
            f"SUMO {version} is installed; the co-simulation needs SUMO {SUMO_VERSION}: "
            f'pip install "cacc-mpc[sumo]" (pins eclipse-sumo, libsumo, traci and sumolib {SUMO_VERSION})'
        )


def binary(name: str) -> str:
    """Path of SUMO's program ``name`` (``sumo``, ``netconvert``): from the ``eclipse-sumo``
    package, else the PATH; a :class:`SimulationError` if neither has it."""
    with contextlib.suppress(ImportError):  # no eclipse-sumo package: the PATH's
        import sumo

        candidate = Path(sumo.SUMO_HOME) / "bin" / name
        if candidate.exists():
            return str(candidate)
    found = shutil.which(name)
    if found is None:
        raise SimulationError(f"SUMO's {name} was not found: {INSTALL_HINT}")
    return found


def first_line(err: BaseException) -> str:
    """The first non-empty line of an exception's message (SUMO's are often several lines)."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return lines[0] if lines else type(err).__name__


def start(libsumo: Any, arguments: list[str]) -> None:
    """Start SUMO in this process with ``arguments`` (a :class:`SimulationError` with SUMO's
    first error line if it refuses them, e.g. a network file that does not parse)."""
    with contextlib.suppress(Exception):  # a previous run left open (an exception mid-run)
        libsumo.close()
    try:
        libsumo.start([binary("sumo"), *arguments])
    except Exception as err:  # libsumo raises its own TraCIException / FatalTraCIError
        raise SimulationError(f"SUMO did not start: {first_line(err)}") from None


def close(libsumo: Any) -> None:
    """Close SUMO (nothing if it is closed already)."""
    with contextlib.suppress(Exception):
        libsumo.close()
