"""A registry of config classes by name: one type for the controllers and the plants.

``Registry("controller", ControllerConfig)`` holds the classes that ``register`` was applied
to, each under its ``name`` class attribute; :meth:`Registry.create` builds one from keyword
overrides with unknown keys rejected. A second class under a name already taken is an
error (two modules claiming ``"acc"`` would otherwise depend on their import order); the
same class registered again, as a module reload does, is not.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from .errors import ConfigError, reject_unknown_keys

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")


class Registry(Generic[T]):
    """Config classes of one kind (``what``: "controller", "plant") under their ``name``."""

    def __init__(self, what: str) -> None:
        self.what = what
        self._classes: dict[str, type[T]] = {}

    def register(self, cls: type[T]) -> type[T]:
        """Class decorator: make ``cls`` available under ``cls.name`` (a non-empty string not
        taken by another class)."""
        name = getattr(cls, "name", "")
        if not isinstance(name, str) or not name:
            raise ConfigError(f"{cls.__name__}.name must be a non-empty string, got {name!r}")
        taken = self._classes.get(name)
        if taken is not None and (taken.__module__, taken.__qualname__) != (cls.__module__, cls.__qualname__):
            raise ConfigError(
                f"{self.what} name {name!r} is taken by {taken.__module__}.{taken.__qualname__}; "
                f"{cls.__module__}.{cls.__qualname__} needs another name"
            )
        self._classes[name] = cls
        return cls

    def names(self) -> list[str]:
        """The registered names, sorted."""
        return sorted(self._classes)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self._classes

    def __getitem__(self, name: str) -> type[T]:
        return self._classes[name]

    def create(self, name: str, **overrides: Any) -> T:
        """An instance of the class registered as ``name`` (which must be in the registry)
        with ``overrides``, unknown field names rejected."""
        cls = self._classes[name]
        reject_unknown_keys(cls.__name__, overrides, {f.name for f in dataclasses.fields(cls)})
        return cls(**overrides)
