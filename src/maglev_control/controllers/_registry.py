"""The controller registry: names -> classes, and compiled laws -> kernel ids.

Two tables live here:

* **names**: ``register_controller(cls)`` files a :class:`Controller` subclass
  under ``cls.name``; :func:`get_controller` builds one from a registered name, a
  ``"package.module:Class"`` reference (imported and registered on first use), an
  installed package's entry point (group :data:`ENTRY_POINT_GROUP`), a class or
  an instance.
* **laws**: every distinct compiled law (a numba ``njit`` function, the class's
  ``kernel``) gets the next integer id, in the order the laws are first seen; no
  class writes an id by hand. The engine generates its compiled dispatch from this
  table the first time it runs a compiled simulation and *seals* it
  (:func:`seal_laws`): the dispatch is then inlined into the cached kernel, so a law
  that arrives later cannot join this process's kernel and is refused with a message
  that names the fix.
"""

from __future__ import annotations

import importlib
import warnings
from typing import TYPE_CHECKING, Any

from ..errors import ConfigurationError, ParameterError, UnknownNameError

if TYPE_CHECKING:  # pragma: no cover
    from ._base import Controller

__all__ = ["register_controller", "get_controller", "controller_names", "controller_class",
           "registered_classes", "law_id", "laws", "seal_laws", "is_sealed",
           "ENTRY_POINT_GROUP"]

#: entry-point group through which installed packages register controllers:
#: ``[project.entry-points."maglev_control.controllers"] mypid = "mypkg.laws:MyPID"``
ENTRY_POINT_GROUP = "maglev_control.controllers"

_NAMES: dict[str, type] = {}
_LAWS: list[Any] = []
_SEALED = False
_ENTRY_POINTS_LOADED = False


def _check_class(cls: Any) -> None:
    from ._base import Controller

    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise TypeError(f"register_controller needs a Controller subclass, got {cls!r}")
    if not isinstance(cls.name, str) or not cls.name:
        raise ParameterError(f"{cls.__name__}.name must be a non-empty string")
    if ":" in cls.name:
        raise ParameterError(f"{cls.__name__}.name must not contain ':' (reserved for "
                             f"'package.module:Class' references), got {cls.name!r}")


def register_controller(cls: type[Controller]) -> type[Controller]:
    """Register a controller class under ``cls.name`` (usable as a decorator).

    Its compiled law, if it has one, gets a kernel id. Registering the same class
    again is harmless; another class under a taken name is refused.

    Parameters
    ----------
    cls : type
        A :class:`Controller` subclass with a non-empty ``name``.

    Returns
    -------
    type
        ``cls`` itself, so that the function works as a class decorator.

    Raises
    ------
    ConfigurationError
        A new compiled law arrives after the compiled engine was sealed.
    """
    _check_class(cls)
    other = _NAMES.get(cls.name)
    if other is not None and other is not cls:
        raise ConfigurationError(
            f"controller name {cls.name!r} is taken by {other.__module__}.{other.__qualname__}; "
            f"give {cls.__module__}.{cls.__qualname__} another name")
    if cls.kernel is not None:
        law_id(cls.kernel, who=f"{cls.__module__}.{cls.__qualname__}")
    _NAMES[cls.name] = cls
    return cls


def law_id(law: Any, who: str = "a controller") -> int:
    """The kernel id of a compiled law, assigning the next one to a new law."""
    for k, known in enumerate(_LAWS):
        if known is law:
            return k
    if not hasattr(law, "py_func"):
        raise ParameterError(f"{who}: its kernel must be a numba njit function, got {law!r}")
    if _SEALED:
        raise ConfigurationError(
            f"{who} brings a compiled law ({law.py_func.__module__}."
            f"{law.py_func.__qualname__}) after this process's compiled engine was sealed by "
            f"its first compiled run; register the controller before that run (import its "
            f"module first, name it as 'package.module:Class', or declare an entry point in "
            f"the group {ENTRY_POINT_GROUP!r}), start a new process, or run it with "
            f"engine='python'")
    _LAWS.append(law)
    return len(_LAWS) - 1


def laws() -> tuple[Any, ...]:
    """The compiled laws in kernel-id order."""
    return tuple(_LAWS)


def seal_laws() -> tuple[Any, ...]:
    """Close the law table (called by the engine before its first compiled run)."""
    global _SEALED
    _SEALED = True
    return tuple(_LAWS)


def is_sealed() -> bool:
    """True once the compiled engine of this process has been built."""
    return _SEALED


def _load_entry_points() -> None:
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = ep.load()
            register_controller(cls)
        except Exception as exc:  # noqa: BLE001 - a broken plugin must not break the package
            warnings.warn(f"controller entry point {ep.name!r} ({ep.value}) could not be "
                          f"registered: {type(exc).__name__}: {exc}", stacklevel=3)
            continue
        if ep.name != cls.name and ep.name not in _NAMES:
            _NAMES[ep.name] = cls


def controller_names() -> tuple[str, ...]:
    """Names of the registered controllers (installed entry points included), sorted.

    Returns
    -------
    tuple of str
        The registry keys, as ``get_controller`` and ``--controller`` accept them.
    """
    _load_entry_points()
    return tuple(sorted(_NAMES))


def registered_classes() -> tuple[type, ...]:
    """The registered classes, in registration order (each once).

    Returns
    -------
    tuple of type
        The :class:`Controller` subclasses.
    """
    return tuple(dict.fromkeys(_NAMES.values()))


def _import_reference(ref: str) -> type:
    mod_name, _, attr = ref.partition(":")
    if not mod_name or not attr:
        raise UnknownNameError(f"controller reference {ref!r} must read 'package.module:Class'")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        raise UnknownNameError(f"controller reference {ref!r}: cannot import module "
                               f"{mod_name!r} ({exc}); is it on the Python path?") from None
    obj: Any = mod
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise UnknownNameError(f"controller reference {ref!r}: module {mod_name!r} has no "
                                   f"{attr!r}") from None
    return obj


def controller_class(spec: str | type) -> type:
    """The class a name, a ``"package.module:Class"`` reference or a class stands for.

    A class reached by reference, or given directly, is registered on the way (so its
    compiled law joins the dispatch when that is still open).

    Parameters
    ----------
    spec : str or type
        A registered name (``"pd"``), a ``"package.module:Class"`` reference, or a
        :class:`Controller` subclass.

    Returns
    -------
    type
        The controller class.

    Raises
    ------
    UnknownNameError
        An unknown name, or a reference that cannot be imported.
    """
    from ._base import Controller

    if isinstance(spec, type):
        if not issubclass(spec, Controller):
            raise TypeError(f"controller must be a Controller subclass, got {spec!r}")
        if spec.kernel is not None and _NAMES.get(spec.name) is not spec:
            # an unregistered class: its law needs an id (its name may clash; the law matters)
            law_id(spec.kernel, who=f"{spec.__module__}.{spec.__qualname__}")
        return spec
    if not isinstance(spec, str):
        raise TypeError(f"controller must be a name, 'package.module:Class', a Controller "
                        f"subclass or an instance, got {spec!r}")
    if ":" in spec:
        cls = _import_reference(spec)
        _check_class(cls)
        if _NAMES.get(cls.name) is not cls:
            register_controller(cls)
        return cls
    cls = _NAMES.get(spec)
    if cls is None:
        _load_entry_points()
        cls = _NAMES.get(spec)
    if cls is None:
        raise UnknownNameError(
            f"unknown controller {spec!r}; registered: {', '.join(controller_names())} "
            f"(or give your own as 'package.module:Class')")
    return cls


def get_controller(spec: str | type | Controller, **params: Any) -> Controller:
    """A controller from a registered name, ``"package.module:Class"``, a class or an instance.

    Parameters
    ----------
    spec : str, type or Controller
        What :func:`controller_class` accepts, or an instance (returned as it is; then
        no ``params`` may be given).
    **params
        The controller's parameters (``maglev controllers`` lists them with units);
        unknown names are refused, naming the allowed ones.

    Returns
    -------
    Controller
        The built, validated controller.

    Examples
    --------
    >>> get_controller("pd", kp_N_per_m=8e4).params["kp_N_per_m"]
    80000.0
    """
    from ._base import Controller

    if isinstance(spec, Controller):
        if params:
            raise TypeError("parameters cannot be given together with a controller instance")
        controller_class(type(spec))
        return spec
    return controller_class(spec)(**params)
