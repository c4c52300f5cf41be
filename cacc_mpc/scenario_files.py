"""Scenario files: a :class:`~cacc_mpc.scenario.Scenario` as TOML text and back.

A researcher saves a run's exact setup with ``Path("run.toml").write_text(sc.to_toml())``
and anyone re-creates it with ``Scenario.from_toml("run.toml")``: the same scenario (``==``),
so the same seed gives the same run, bit for bit. TOML (v1.0.0, https://toml.io) is read
with the standard library's :mod:`tomllib` (the ``tomli`` backport before Python 3.11) and
written with ``tomli-w``.

The file mirrors the dataclass tree, one TOML table per dataclass, one key per field, named
as the field is named in Python::

    format = 1                      # the version of this layout (FORMAT_VERSION)
    name = "paper_braking"
    duration_s = 300.0
    ...
    [leader]
    in_lane_until_s = inf           # TOML writes ∞ as inf
    [leader.profile]
    type = "PiecewiseSpeed"         # which class of a union: its Python name
    initial_speed_mps = 25.0
    changes = [{ start_time_s = 150.0, target_speed_mps = 8.333333333333334, accel_mps2 = 4.5 }]
    [[followers]]
    initial_gap_m = 140.0
    ...
    [followers.controller]
    name = "acc"                    # a controller or plant config: its registered name
    time_gap_s = 1.1
    ...
    [channel]
    none = ["loss_delay_s"]         # the fields that are None

Rules of the format:

- A file written by :func:`to_toml` states every field of every table, defaults included,
  so it reproduces the run even after a default changes. A key left out of a hand-written
  file takes the field's default; a field without a default must be given.
- Floats are written by ``repr`` (the shortest text that reads back to the same float64) and
  ∞ as ``inf``; an integer given for a float field is read as that float. Integers are read
  exactly, of any size (TOML promises 64 bits: a seed ≥ 2⁶³ is exact for Python's reader
  but may be refused by other TOML readers).
- TOML has no null, so a field whose value is None is listed in the table's ``none`` array
  (always, whatever the field's default: a field whose default is a number but that is set
  to None reads back as None, not as its default).
- A controller config (``VehicleSpec.controller``) and a plant config (``VehicleSpec.plant``)
  are named by their registered ``name`` (:data:`cacc_mpc.controllers.base.CONTROLLERS`,
  :data:`cacc_mpc.plants.base.PLANTS`; plus :data:`UNREGISTERED_CONTROLLERS`, the package's
  own cruise control). A user's config class can be written only once it is registered
  (``@cacc_mpc.controllers.register``), and read only where its module has been imported;
  an unregistered one is a :class:`~cacc_mpc.errors.ConfigError` naming the class. A leader
  profile and a fault are named by their class (``type = "SineSpeed"``, ``type =
  "V2VOutage"``).
- Reading checks, before any object is built: the file is a regular file (not a directory, a
  FIFO or a device, which could block or never end) of at most :data:`MAX_FILE_BYTES`,
  UTF-8 TOML, ``format = 1``, no key a table does not have (naming the key and the table),
  every value of the field's type (naming the field, the value and the type). Then every
  object is built by its class, so its own ``__post_init__`` checks run and raise the same
  :class:`~cacc_mpc.errors.ConfigError` or :class:`~cacc_mpc.errors.ConfigTypeError` as the
  Python API, prefixed by where in the file the table is (``[followers[1].controller]``).

Where this module sits (the import-linter layers in ``pyproject.toml``). ``Scenario.to_toml``
and ``Scenario.from_toml`` are methods of :class:`~cacc_mpc.scenario.Scenario`, so the
module they call must lie *below* ``scenario`` (a lower layer never imports a higher one, not
even lazily). It lies just below it and above every module whose config classes it names
(``controllers``, ``plants``, ``sensors``, ``channel``, ``leader``, ``faults``, ``road``), and it
never imports ``scenario``: the conversion is driven by each dataclass's fields and their type
annotations (:func:`typing.get_type_hints`), so :class:`Scenario`, :class:`LeaderSpec` and
:class:`VehicleSpec` reach it as the class ``Scenario.from_toml`` is called on and through
the annotations of that class (``followers: tuple[VehicleSpec, ...]``). The alternative, a
module above ``scenario`` with functions only, would have left ``Scenario`` without the methods;
monkey-patching them on from above would make them exist only after an import elsewhere.
A new field of any config in the tree is written and read with no change here.
"""

from __future__ import annotations

import dataclasses
import os
import stat
import sys
import types
import typing
from typing import Any, TypeVar, Union

import tomli_w

from ._version import __version__
from .controllers import ControllerConfig  # the package: every law registered
from .controllers.base import CONTROLLERS
from .controllers.cruise import CruiseConfig
from .errors import CaccError, ConfigError, ConfigTypeError, reject_unknown_keys
from .plants import PlantConfig
from .plants.base import PLANTS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10: the backport (a conditional dependency in pyproject.toml)
    import tomli as tomllib

T = TypeVar("T")

FORMAT_VERSION = 1
"""The ``format`` key of the files this module writes and the only one it reads."""
FORMAT_KEY = "format"
NONE_KEY = "none"
"""A table's array of the fields that are None (TOML has no null)."""
TYPE_KEY = "type"
"""Which class of a union (a leader profile, a fault) a table holds: the class's name."""
NAME_KEY = "name"
"""Which registered config (a controller, a plant) a table holds: its registered name."""
MAX_FILE_BYTES = 2**20
"""Largest scenario file or text read [bytes], 1 MiB. A follower with every field written
takes about 1.4 kB with the MPC and the lag plant and 3.1 kB with the detailed plant's engine
maps, so a platoon of 330 such cars fits (measured in tests/test_scenario_files.py); a
bigger file is not a scenario of this package and is refused before it is parsed."""

UNREGISTERED_CONTROLLERS: tuple[type[ControllerConfig], ...] = (CruiseConfig,)
"""Controller configs of the package that are not registered among the following laws but
appear in its scenarios (the cruise control of :func:`cacc_mpc.scenarios.cut_out` and
:func:`~cacc_mpc.scenarios.merge`): a file names them by their ``name`` like the registered
ones."""

_REGISTRY_BASES: dict[type, str] = {ControllerConfig: "controller", PlantConfig: "plant"}


# --------------------------------------------------------------------------- the classes by name


def _registered(base: type) -> dict[str, type]:
    """Name → class of the configs a file may name for a field typed ``base``."""
    if base is PlantConfig:
        return {name: PLANTS[name] for name in PLANTS.names()}
    known: dict[str, type] = {cls.name: cls for cls in UNREGISTERED_CONTROLLERS}
    known.update({name: CONTROLLERS[name] for name in CONTROLLERS.names()})
    return known


_FIELDS: dict[type, tuple[tuple[str, Any, bool], ...]] = {}


def _fields(cls: type) -> tuple[tuple[str, Any, bool], ...]:
    """(name, resolved annotation, required) of each ``__init__`` field of the dataclass ``cls``."""
    if cls in _FIELDS:
        return _FIELDS[cls]
    try:
        hints = typing.get_type_hints(cls)
    except Exception as err:  # a user's class whose annotations name something not importable
        raise ConfigTypeError(f"the field types of {_qualified(cls)} cannot be resolved ({err})") from None
    missing = dataclasses.MISSING
    _FIELDS[cls] = tuple(
        (f.name, hints[f.name], f.default is missing and f.default_factory is missing)
        for f in dataclasses.fields(cls)
        if f.init
    )
    return _FIELDS[cls]


def _qualified(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _optional_inner(hint: Any) -> Any:
    """``X`` for ``X | None``, else None."""
    if typing.get_origin(hint) in (Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) < len(typing.get_args(hint)):
            return args[0] if len(args) == 1 else Union[tuple(args)]  # noqa: UP007 - built at run time
    return None


def _union_members(hint: Any) -> tuple[type, ...] | None:
    """The dataclasses of a union of dataclasses (``LeaderProfile``, ``Fault``), else None."""
    if typing.get_origin(hint) in (Union, types.UnionType):
        args = typing.get_args(hint)
        if all(isinstance(a, type) and dataclasses.is_dataclass(a) for a in args):
            return args
    return None


def _table(where: str) -> str:
    return f"[{where}]" if where else "the top-level table"


def _toml_type(value: Any) -> str:
    names = {bool: "boolean", int: "integer", float: "float", str: "string", list: "array", dict: "table"}
    return names.get(type(value), type(value).__name__)


# --------------------------------------------------------------------------- writing


def to_toml(root: Any) -> str:
    """The TOML text of the dataclass tree ``root`` (a :class:`~cacc_mpc.scenario.Scenario`)
    with ``format = 1`` first (module docstring); a value the format cannot hold (an
    unregistered controller config, say) is a :class:`ConfigError` naming where it is."""
    table = {FORMAT_KEY: FORMAT_VERSION, **_encode_table(root, "", reserved=(FORMAT_KEY,))}
    header = f"# cacc_mpc scenario file (format {FORMAT_VERSION}), written by cacc_mpc {__version__}.\n"
    return header + tomli_w.dumps(table)


def _encode_table(obj: Any, where: str, reserved: tuple[str, ...] = ()) -> dict[str, Any]:
    """One dataclass as a table: every field, None ones listed under :data:`NONE_KEY`."""
    table: dict[str, Any] = {}
    none: list[str] = []
    for name, hint, _ in _fields(type(obj)):
        if name in (*reserved, NONE_KEY):
            raise ConfigError(
                f"{type(obj).__name__}.{name} at {_table(where)} cannot be written: the scenario file uses the key "
                f"{name!r} for itself"
            )
        value = getattr(obj, name)
        if value is None:
            none.append(name)
        else:
            table[name] = _encode(value, hint, f"{where}.{name}" if where else name)
    if none:
        table[NONE_KEY] = none
    return table


def _encode(value: Any, hint: Any, where: str) -> Any:
    """``value`` of a field annotated ``hint`` as a TOML value."""
    inner = _optional_inner(hint)
    if inner is not None:
        hint = inner
    if hint is bool or hint is str or hint is int or hint is float:
        return _scalar(value, hint, where)
    origin = typing.get_origin(hint)
    if origin is tuple:
        return _encode_array(value, typing.get_args(hint), where)
    if hint in _REGISTRY_BASES:
        cls = type(value)
        name = getattr(cls, "name", None)
        known = _registered(hint)
        if not isinstance(value, hint) or not isinstance(name, str) or known.get(name) is not cls:
            what = _REGISTRY_BASES[hint]
            register = "cacc_mpc.controllers.register" if what == "controller" else "cacc_mpc.plants.register_plant"
            raise ConfigError(
                f"{where}: {_qualified(cls)} is not a registered {what} config, so a scenario file cannot name it; "
                f"register it with @{register} under a name of its own (registered: {', '.join(sorted(known))}), "
                "and import its module before reading the file"
            )
        return {NAME_KEY: name, **_encode_table(value, where, reserved=(NAME_KEY,))}
    members = _union_members(hint)
    if members is not None:
        if type(value) not in members:
            raise ConfigTypeError(
                f"{where} must be one of {', '.join(m.__name__ for m in members)}, got {value!r} "
                f"({type(value).__name__})"
            )
        return {TYPE_KEY: type(value).__name__, **_encode_table(value, where, reserved=(TYPE_KEY,))}
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if type(value) is not hint:  # a subclass would be read back as its base
            raise ConfigTypeError(f"{where} must be a {hint.__name__}, got {value!r} ({type(value).__name__})")
        return _encode_table(value, where)
    raise ConfigTypeError(f"{where} is annotated {hint!r}, a type a scenario file cannot hold")


def _encode_array(value: Any, args: tuple[Any, ...], where: str) -> list[Any]:
    if not isinstance(value, tuple | list):
        raise ConfigTypeError(f"{where} must be a tuple, got {value!r} ({type(value).__name__})")
    hints = _item_hints(args, len(value), where)
    return [_encode(v, h, f"{where}[{k}]") for k, (v, h) in enumerate(zip(value, hints, strict=True))]


def _item_hints(args: tuple[Any, ...], count: int, where: str) -> tuple[Any, ...]:
    """The annotation of each item of a ``tuple[X, ...]`` or ``tuple[X, Y]`` of ``count`` items."""
    if len(args) == 2 and args[1] is Ellipsis:
        return (args[0],) * count
    if count != len(args):
        raise ConfigError(f"{where} must hold {len(args)} values, got {count}")
    return args


def _scalar(value: Any, hint: type, where: str) -> Any:
    """A bool, str, int or float of a field annotated ``hint``; an int is taken for a float."""
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigTypeError(f"{where} must be a number, got {value!r} ({_toml_type(value)})")
        try:
            return float(value)
        except OverflowError:  # an integer of hundreds of digits
            raise ConfigError(f"{where} = {value} is too large for a float") from None
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigTypeError(f"{where} must be an integer, got {value!r} ({_toml_type(value)})")
        return value
    if not isinstance(value, hint):
        wanted = "true or false" if hint is bool else "a string"
        raise ConfigTypeError(f"{where} must be {wanted}, got {value!r} ({_toml_type(value)})")
    return value


# --------------------------------------------------------------------------- reading


def from_toml(cls: type[T], source: str | os.PathLike[str]) -> T:
    """The ``cls`` (a :class:`~cacc_mpc.scenario.Scenario`) of a scenario file or text.

    ``source`` is TOML text when it is a ``str`` holding a line break (a scenario's text
    always has several lines), else the path of a file (a ``str`` or a :class:`pathlib.Path`;
    a ``Path`` is always a path). Every check of the module docstring applies; an error is
    a :class:`ConfigError` or :class:`ConfigTypeError` naming the file (or "scenario text"),
    the table and the field."""
    if isinstance(source, str) and "\n" in source:
        label, text = "scenario text", source
        if len(text.encode("utf-8", "surrogatepass")) > MAX_FILE_BYTES:
            raise ConfigError(f"{label} is larger than {MAX_FILE_BYTES} bytes, the limit of a scenario file")
    elif isinstance(source, str | os.PathLike):
        path = os.fspath(source)
        label = f"scenario file {path!r}"
        text = _read_file(path, label)
    else:
        raise ConfigTypeError(
            f"Scenario.from_toml needs TOML text or the path of a .toml file, got {source!r} ({type(source).__name__})"
        )
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{label} is not valid TOML: {err}") from None
    except RecursionError:
        raise ConfigError(f"{label} nests arrays or tables too deeply to be a scenario") from None
    try:
        _check_format(table)
        return _decode_table(cls, table, "", reserved=(FORMAT_KEY,))
    except CaccError as err:
        raise type(err)(f"{label}: {err}") from err


def _read_file(path: str | bytes, label: str) -> str:
    """The text of a regular file of at most :data:`MAX_FILE_BYTES`. The file is opened
    without blocking and checked on its descriptor, so a FIFO (which would wait for a writer)
    or a device such as ``/dev/zero`` (which never ends) is refused, not read."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        hint = " (TOML text is read as text only when it holds a line break)" if "=" in os.fsdecode(path) else ""
        raise ConfigError(f"{label} does not exist{hint}") from None
    except OSError as err:
        raise ConfigError(f"{label} cannot be opened ({err.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ConfigError(f"{label} is not a regular file (a directory, FIFO or device); give a .toml file")
        with os.fdopen(fd, "rb", closefd=False) as stream:
            data = stream.read(MAX_FILE_BYTES + 1)  # bounded even if the size changed after fstat
    finally:
        os.close(fd)
    if info.st_size > MAX_FILE_BYTES or len(data) > MAX_FILE_BYTES:
        raise ConfigError(f"{label} is larger than {MAX_FILE_BYTES} bytes, the limit of a scenario file")
    try:
        return data.decode("utf-8-sig")  # a byte-order mark, as some editors write, is dropped
    except UnicodeDecodeError as err:
        raise ConfigError(f"{label} is not UTF-8 text (byte {err.start}); TOML files are UTF-8") from None


def _check_format(table: dict[str, Any]) -> None:
    version = table.get(FORMAT_KEY)
    if version is None:
        raise ConfigError(
            f"no {FORMAT_KEY!r} key: a cacc_mpc scenario file starts with {FORMAT_KEY} = {FORMAT_VERSION} "
            "(Scenario.to_toml writes it)"
        )
    if isinstance(version, bool) or not isinstance(version, int):
        raise ConfigTypeError(f"{FORMAT_KEY} must be an integer, got {version!r} ({_toml_type(version)})")
    if version != FORMAT_VERSION:
        raise ConfigError(
            f"{FORMAT_KEY} = {version} is not a scenario-file format this cacc_mpc {__version__} reads "
            f"(it reads {FORMAT_KEY} = {FORMAT_VERSION})"
        )


def _decode_table(cls: type[T], raw: Any, where: str, reserved: tuple[str, ...] = ()) -> T:
    """An object of the dataclass ``cls`` from the TOML table ``raw`` (module docstring)."""
    if not isinstance(raw, dict):
        raise ConfigTypeError(f"{where} must be a table, got {raw!r} ({_toml_type(raw)})")
    fields = _fields(cls)
    names = {name for name, _, _ in fields}
    owner = f"{_table(where)} ({cls.__name__})"
    reject_unknown_keys(owner, raw, names | {NONE_KEY, *reserved})
    none = raw.get(NONE_KEY, [])
    if not isinstance(none, list) or not all(isinstance(n, str) for n in none):
        raise ConfigTypeError(f"{owner}: {NONE_KEY} must be an array of field names, got {none!r}")
    reject_unknown_keys(f"{owner} {NONE_KEY} = [...]", dict.fromkeys(none), names)
    twice = sorted(set(none) & set(raw))
    if twice:
        raise ConfigError(f"{owner} gives {', '.join(map(repr, twice))} a value and lists it in {NONE_KEY} = [...]")
    kwargs: dict[str, Any] = {}
    for name, hint, required in fields:
        path = f"{where}.{name}" if where else name
        if name in none:
            kwargs[name] = None
        elif name in raw:
            kwargs[name] = _decode(raw[name], hint, path)
        elif required:
            raise ConfigError(f"{owner} needs the key {name!r} ({cls.__name__}.{name} has no default)")
    try:
        return cls(**kwargs)
    except CaccError as err:  # the class's own checks, as in the Python API, with the place in the file
        raise type(err)(f"{_table(where)}: {err}") from err


def _decode(raw: Any, hint: Any, where: str) -> Any:
    """The Python value of the TOML value ``raw`` for a field annotated ``hint``."""
    inner = _optional_inner(hint)
    if inner is not None:
        hint = inner
    if hint is bool or hint is str or hint is int or hint is float:
        return _scalar(raw, hint, where)
    if typing.get_origin(hint) is tuple:
        if not isinstance(raw, list):
            raise ConfigTypeError(f"{where} must be an array, got {raw!r} ({_toml_type(raw)})")
        hints = _item_hints(typing.get_args(hint), len(raw), where)
        return tuple(_decode(v, h, f"{where}[{k}]") for k, (v, h) in enumerate(zip(raw, hints, strict=True)))
    if hint in _REGISTRY_BASES:
        return _decode_tagged(raw, where, NAME_KEY, _registered(hint), f"a registered {_REGISTRY_BASES[hint]}")
    members = _union_members(hint)
    if members is not None:
        return _decode_tagged(raw, where, TYPE_KEY, {m.__name__: m for m in members}, "one of")
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return _decode_table(hint, raw, where)
    raise ConfigTypeError(f"{where} is annotated {hint!r}, a type a scenario file cannot hold")


def _decode_tagged(raw: Any, where: str, key: str, classes: dict[str, type], what: str) -> Any:
    """A table whose ``key`` names its class among ``classes``."""
    if not isinstance(raw, dict):
        raise ConfigTypeError(f"{where} must be a table, got {raw!r} ({_toml_type(raw)})")
    tag = raw.get(key)
    if tag not in classes:
        given = "no key" if tag is None else f"{key} = {tag!r}"
        raise ConfigError(
            f"[{where}] needs {key} = {what} {', '.join(map(repr, sorted(classes)))}, got {given}"
            + ("; a user's config is found once its module, which registers it, is imported" if key == NAME_KEY else "")
        )
    return _decode_table(classes[tag], raw, where, reserved=(key,))
