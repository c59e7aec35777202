"""``derived``: a computed-once attribute, as ``functools.cached_property`` without its lock."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Generic, TypeVar, overload

__all__ = ["derived"]

T = TypeVar("T")


class derived(Generic[T]):  # noqa: N801 (a decorator, named as ``functools.cached_property``)
    """``functools.cached_property`` without its lock: computed on first read, then kept.

    The value is stored in the instance's ``__dict__`` under the attribute's name, so later
    reads find it there and never call this descriptor (as ``cached_property`` does; frozen
    dataclasses too). Python 3.11's ``cached_property`` takes a lock on every first read
    (3.12 dropped it); layouts, priors and factors are made every step and most of their
    derived data is read once, where the lock costs about as much as the value. Two threads
    reading the same new attribute at once may both compute it: the value is a function of
    the instance alone, so either result is the same.
    """

    def __init__(self, func: Callable[[Any], T]) -> None:
        self.func = func
        self.name = func.__name__
        self.__doc__ = func.__doc__

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, instance: None, owner: type | None = None) -> derived[T]: ...

    @overload
    def __get__(self, instance: object, owner: type | None = None) -> T: ...

    def __get__(self, instance: object | None, owner: type | None = None) -> T | derived[T]:
        if instance is None:
            return self
        value = self.func(instance)
        instance.__dict__[self.name] = value
        return value
