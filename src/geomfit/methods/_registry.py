"""The method registry: one read-only mapping from the theory's names to methods."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

__all__ = ["MethodSpec", "MethodOutput", "MethodContext", "METHODS", "register", "get_method"]


@dataclass(frozen=True)
class MethodOutput:
    """What a method returns, in the coordinates of the problem it was given.

    ``u`` (P, n), ``n_iter`` (P,) int, ``status`` (P,) int (:class:`~geomfit.Status`).
    """

    u: np.ndarray
    n_iter: np.ndarray
    status: np.ndarray
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class MethodContext:
    """Options handed to a method."""

    tol: float = 1e-10
    max_iter: int = 100
    u0: np.ndarray | None = None
    options: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class MethodSpec:
    """A registered method.

    Attributes
    ----------
    name : str
        The theory's name (``"hyper_ls"``).
    func : callable
        ``func(problem, ctx) -> MethodOutput`` on a flat batch.
    iterative : bool
    invariant : bool
        Whether the estimate is equivariant under translations and scalings of the
        data; such methods run on normalized data (better conditioning).
    constrained : bool
        Whether the method enforces the model's internal constraints (refuses
        models without constraints when ``requires_constraints``).
    requires_constraints : bool
    minimizes : str
        One line: what the method minimizes or solves.
    reference : str
        Paper and equation.
    options : tuple of str
        Method-specific keyword options accepted through ``fit(..., **options)``.
    metric_aware : bool
        A non-invariant method that still runs on normalized data, solving its
        original problem through ``Problem.metric`` (better conditioning).
    """

    name: str
    func: Callable[..., MethodOutput]
    iterative: bool
    invariant: bool
    minimizes: str
    reference: str
    constrained: bool = False
    requires_constraints: bool = False
    options: tuple[str, ...] = ()
    metric_aware: bool = False


class _Registry(Mapping[str, MethodSpec]):
    def __init__(self) -> None:
        self._d: dict[str, MethodSpec] = {}

    def __getitem__(self, key: str) -> MethodSpec:
        return self._d[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __repr__(self) -> str:
        return f"METHODS({', '.join(self._d)})"

    def _add(self, spec: MethodSpec) -> None:
        if spec.name in self._d:
            raise ValueError(f"method {spec.name!r} registered twice")
        self._d[spec.name] = spec


_REGISTRY = _Registry()
METHODS: Mapping[str, MethodSpec] = MappingProxyType(_REGISTRY._d)  # read-only view


def register(**kwargs) -> Callable:
    """Decorator registering ``func(problem, ctx)`` as a method."""

    def deco(func):
        _REGISTRY._add(MethodSpec(func=func, **kwargs))
        return func

    return deco


def get_method(name: str) -> MethodSpec:
    """Look a method up, raising :class:`InvalidParameterError` listing the valid names."""
    spec = _REGISTRY._d.get(name) if type(name) is str else None
    if spec is not None:
        return spec
    from ..errors import InvalidParameterError

    if not isinstance(name, str):
        raise InvalidParameterError(f"method must be a string, got {type(name).__name__}")
    try:
        return METHODS[name]
    except KeyError:
        raise InvalidParameterError(
            f"unknown method {name!r}; valid methods: {', '.join(sorted(METHODS))}"
        ) from None
