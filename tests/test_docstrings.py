"""Every public function, class and method documents its parameters (numpydoc).

"Public" is what a user is told to import: the names in ``__all__`` of every module
whose dotted path has no part starting with ``_`` (names a public package re-exports
from a private module count, under their public name). For each one:

* every parameter of the signature (not ``self``/``cls``, not ``*args``/``**kwargs``)
  is named in its ``Parameters`` (or ``Other Parameters``) section -- for a class, in
  the class docstring (the numpydoc convention for ``__init__``), where a dataclass may
  use ``Attributes`` instead;
* a function or method annotated to return something other than ``None`` has a
  ``Returns`` (or ``Yields``) section;
* a documented parameter exists in the signature (a renamed argument cannot leave
  a stale entry behind).

The sections are parsed by numpydoc's own parser, as python-control's docstring test
does. Run ``python tests/test_docstrings.py [PREFIX]`` to list what is missing.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import sys
import warnings

from numpydoc.docscrape import NumpyDocString

import maglev_control


def public_modules():
    yield maglev_control
    for info in pkgutil.walk_packages(maglev_control.__path__, "maglev_control."):
        if any(part.startswith("_") for part in info.name.split(".")[1:]):
            continue
        yield importlib.import_module(info.name)


def _signature_params(func, method: bool = True) -> list[str]:
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        return []
    params = list(sig.parameters.values())
    if method and params and params[0].name in ("self", "cls"):
        params = params[1:]
    return [p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def _returns_value(func) -> bool:
    try:
        ann = inspect.signature(func).return_annotation
    except (TypeError, ValueError):
        return False
    if ann is inspect.Signature.empty:
        return False
    return ann not in (None, "None", type(None), "NoReturn", "Never")


def _parse(doc: str | None) -> NumpyDocString:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return NumpyDocString(inspect.cleandoc(doc or ""))


def _names(entries) -> set[str]:
    out = set()
    for e in entries:
        for n in e.name.split(","):
            out.add(n.strip().lstrip("*"))
    return out


def _inherited_doc(cls, name, func) -> str | None:
    """An override without a docstring has its base's (what ``inspect.getdoc`` and the
    docs site show); its own parameters are then checked against that docstring."""
    if func.__doc__:
        return func.__doc__
    for base in cls.__mro__[1:]:
        member = base.__dict__.get(name)
        if member is not None and getattr(member, "__doc__", None):
            return member.__doc__
    return None


def targets():
    """(qualified name, function, docstring, kind, source object) for every public
    callable."""
    seen: set[int] = set()
    for mod in public_modules():
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name, None)
            if obj is None or id(obj) in seen:
                continue
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if not getattr(obj, "__module__", "").startswith("maglev_control"):
                continue
            seen.add(id(obj))
            qual = f"{mod.__name__}.{name}"
            if inspect.isfunction(obj):
                yield qual, obj, obj.__doc__, "function", obj
                continue
            init = obj.__dict__.get("__init__")
            if init is not None:
                kind = "dataclass" if "__dataclass_fields__" in obj.__dict__ else "class"
                yield qual, init, obj.__doc__, kind, obj
            for mname, member in obj.__dict__.items():
                if mname.startswith("_"):
                    continue
                func = member.__func__ if isinstance(member, (classmethod, staticmethod)) \
                    else member
                if inspect.isfunction(func):
                    yield f"{qual}.{mname}", func, _inherited_doc(obj, mname, func), \
                        "method", func


def _where(func) -> str:
    try:
        path = inspect.getsourcefile(func) or "?"
        line = inspect.getsourcelines(func)[1]
    except (OSError, TypeError):
        return "?"
    return f"{path.split('src/', 1)[-1]}:{line}"


def problems(prefix: str = "") -> list[str]:
    """What is missing, one line each: ``file:line qualified-name: problem``."""
    out = []
    for qual, func, doc, kind, src in targets():
        where = _where(src)
        if not (qual.startswith(prefix) or where.startswith(prefix)):
            continue
        qual = f"{where} {qual}"
        params = _signature_params(func, method=kind != "function")
        parsed = _parse(doc)
        documented = _names(parsed["Parameters"]) | _names(parsed["Other Parameters"])
        if kind == "dataclass":
            documented |= _names(parsed["Attributes"])
        missing = [p for p in params if p not in documented]
        if missing:
            out.append(f"{qual}: parameters not documented: {', '.join(missing)}")
        stale = sorted(_names(parsed["Parameters"]) - set(params) - {"", "..."})
        if stale and not _has_var_kw(func):
            out.append(f"{qual}: documents parameters it does not have: {', '.join(stale)}")
        if kind in ("function", "method") and _returns_value(func) \
                and not (parsed["Returns"] or parsed["Yields"]):
            out.append(f"{qual}: returns a value but has no Returns section")
    return out


def _has_var_kw(func) -> bool:
    try:
        return any(p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL)
                   for p in inspect.signature(func).parameters.values())
    except (TypeError, ValueError):
        return False


def test_the_scan_sees_the_public_api():
    """The scan is not vacuous: it reaches the entry points a user imports."""
    names = {q for q, *_ in targets()}
    for expected in ("maglev_control.simulate", "maglev_control.metrics.step_info",
                     "maglev_control.analysis.loop_margins",
                     "maglev_control.SimulationResult.plot",
                     "maglev_control.controllers.LQRController.gain"):
        assert expected in names, expected
    assert len(names) > 200


def test_the_check_catches_an_undocumented_parameter():
    def f(gap_m: float, current_A: float) -> float:
        """Force.

        Parameters
        ----------
        gap_m : float
            Air gap [m].

        Returns
        -------
        float
        """
        return gap_m

    parsed = _parse(f.__doc__)
    assert _names(parsed["Parameters"]) == {"gap_m"}
    assert set(_signature_params(f)) - _names(parsed["Parameters"]) == {"current_A"}
    assert parsed["Returns"]


def test_public_parameters_are_documented():
    found = problems()
    assert not found, f"{len(found)} public callables are not documented:\n" + "\n".join(found)


if __name__ == "__main__":
    found = problems(sys.argv[1] if len(sys.argv) > 1 else "")
    print("\n".join(found))
    print(f"{len(found)} problems")
