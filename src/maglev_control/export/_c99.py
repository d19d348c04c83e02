"""The C99 files of one exported controller: ``<name>.h`` and ``<name>.c``.

What a firmware engineer gets (``<name>`` the controller's name, ``-`` as ``_``):

* ``<name>_params_t``: one named ``double`` (or ``float``) per packed parameter row of
  the law, with its unit and meaning in a comment, then the initial state values;
  ``<name>_default_params(&prm)`` fills it with the designed values (Riccati
  products, gains, the period, limits) as exact hexadecimal literals;
* ``<name>_state_t`` (the law's explicit state) and ``<name>_signals_t`` (the
  internals the simulations record);
* ``<name>_init(&st, &prm)`` and ``<name>_step(&st, &prm, t_s, gap_m, <channel 2>,
  current_A, reference_m, &sig) -> current command [A]`` (``sig`` may be NULL).

No dynamic memory, no global or static state, no I/O; only ``<math.h>`` and
``<stddef.h>``. The step function's body is translated from the law's own source
(:mod:`._translate`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ._translate import C_KEYWORDS, LIBM, ExportError, LawLayout, TranslatedLaw, translate_law

__all__ = ["CSources", "c_identifier", "c_values", "emit", "FLT_MAX"]

_IDENT = re.compile(r"[^0-9A-Za-z_]")


def c_identifier(text: str) -> str:
    """A C identifier from a name (``arc-paper`` -> ``arc_paper``).

    Parameters
    ----------
    text : str
        The name.

    Returns
    -------
    str
        ``text`` with every character other than ``[0-9A-Za-z_]`` replaced by ``_``,
        prefixed with ``_`` when it is empty or starts with a digit.
    """
    out = _IDENT.sub("_", text)
    return ("_" + out) if (not out or out[0].isdigit()) else out


@dataclass(frozen=True)
class Row:
    """One packed row: its C name, unit and meaning."""

    name: str
    unit: str = ""
    doc: str = ""


@dataclass
class CSources:
    """The generated files and what produced them.

    Attributes
    ----------
    name : str
        The C prefix (a C identifier).
    ctype : {"double", "float"}
        The C arithmetic type.
    header : str
        Text of ``<name>.h``.
    source : str
        Text of ``<name>.c``.
    cdef : str
        The header's declarations without comments, for ``cffi.FFI.cdef``.
    law : TranslatedLaw
        The translated step function.
    layout : LawLayout
        The C names of the law's rows.
    param_rows : tuple of Row
        The packed parameter rows (C name, unit, meaning).
    state_rows : tuple of Row
        The state rows.
    notes : list of str
        Caveats of this export (float32 clamping, libm calls, division by zero).
    """

    name: str
    ctype: str
    header: str
    source: str
    cdef: str
    law: TranslatedLaw
    layout: LawLayout
    param_rows: tuple[Row, ...]
    state_rows: tuple[Row, ...]
    notes: list[str] = field(default_factory=list)

    @property
    def files(self) -> dict[str, str]:
        """File name (``<name>.h``, ``<name>.c``) to its text."""
        return {f"{self.name}.h": self.header, f"{self.name}.c": self.source}


#: the largest finite float32: a parameter beyond it (an "unbounded" limit such as
#: 1e300) is written as +-FLT_MAX in a float32 export, which bounds nothing either
FLT_MAX = float(np.finfo(np.float32).max)


def c_values(values, ctype: str) -> np.ndarray:
    """``values`` as the C struct holds them: float64, or float32 with magnitudes
    beyond float32's range clamped to +-FLT_MAX (not rounded to infinity).

    Parameters
    ----------
    values : array_like
        The values.
    ctype : {"double", "float"}
        The C type.

    Returns
    -------
    numpy.ndarray
        A float64 copy, or the clamped float32 values.
    """
    v = np.asarray(values, dtype=float)
    if ctype == "double":
        return v.copy()
    return np.clip(v, -FLT_MAX, FLT_MAX).astype(np.float32)


def _literal(v: float, ctype: str) -> str:
    v = float(v)
    if ctype == "float":
        f32 = float(c_values([v], ctype)[0])
        return f"{f32.hex()}f /* {f32!r} */"
    return f"{v.hex()} /* {v!r} */"


def _comment(text: str) -> str:
    return text.replace("*/", "* /")


def emit(name: str, kernel, param_rows: tuple[Row, ...], state_rows: tuple[Row, ...],
         signal_names: tuple[str, ...], channel_2: str, params: np.ndarray,
         init_state: np.ndarray, ctype: str, provenance: list[str]) -> CSources:
    """Translate ``kernel`` and write the header and source texts (nothing on disk)."""
    cid = c_identifier(name)
    up = cid.upper()
    sig_rows = tuple(Row(c_identifier(s), "", f"signal {s!r}") for s in signal_names)
    init_names = tuple("init_" + r.name for r in state_rows)
    for what, names in (("parameter and initial-state", tuple(r.name for r in param_rows)
                         + init_names), ("state", tuple(r.name for r in state_rows)),
                        ("signal", tuple(r.name for r in sig_rows))):
        bad = sorted({n for n in names if n in C_KEYWORDS or n == "unused_"}
                     | {n for n in names if names.count(n) > 1})
        if bad:
            raise ExportError(f"controller {name!r}: its {what} names {bad} clash (C keywords, "
                              f"or the same name twice after '-' -> '_')")
    layout = LawLayout(params=tuple(r.name for r in param_rows),
                       state=tuple(r.name for r in state_rows),
                       signals=tuple(r.name for r in sig_rows), channel_2=channel_2)
    law = translate_law(kernel, layout, ctype)
    body = law.body
    T = ctype
    n_p, n_s = len(param_rows), len(state_rows)

    def members(rows: tuple[Row, ...], prefix: str = "") -> list[str]:
        if not rows:
            return [f"    {T} unused_;  /* (this law has none) */"]
        out = []
        for k, r in enumerate(rows):
            unit = f"[{r.unit}] " if r.unit else ""
            out.append(f"    {T} {prefix}{r.name};  /* {k}: {_comment(unit + r.doc).strip()} */")
        return out

    init_rows = tuple(Row("init_" + r.name, r.unit, f"initial {r.name}") for r in state_rows)
    types = [f"/** Parameters: the law's packed rows {0}..{n_p - 1}, then the initial state. */",
             "typedef struct {"] + members(param_rows + init_rows) + [f"}} {cid}_params_t;", "",
             "/** The law's state (explicit: the caller owns it). */", "typedef struct {"] \
        + members(state_rows) + [f"}} {cid}_state_t;", "",
             "/** The internals the simulations record, written by every step. */",
             "typedef struct {"] + members(sig_rows) + [f"}} {cid}_signals_t;", ""]
    protos = [
        "/** Fill *prm with the designed values this file was exported with. */",
        f"void {cid}_default_params({cid}_params_t *prm);",
        "/** Start the law: the state from prm's initial values. */",
        f"void {cid}_init({cid}_state_t *st, const {cid}_params_t *prm);",
        "/** One controller tick at time t_s [s] (from the run's start) on the measured gap",
        f" *  [m], {channel_2} and coil current [A], target gap reference_m [m]; returns",
        " *  the coil-current command [A] (the caller clips it to its driver's range).",
        " *  sig may be NULL. */",
        f"{T} {cid}_step({cid}_state_t *st, const {cid}_params_t *prm, {T} t_s, {T} gap_m,",
        f"    {T} {channel_2}, {T} current_A, {T} reference_m, {cid}_signals_t *sig);",
    ]
    head_comment = ["/*", f" * {cid}.h / {cid}.c: a levitation controller exported to C99."] + \
        [f" * {_comment(line)}" for line in provenance] + [
        f" * Arithmetic: {T} ({'IEEE 754 binary64' if T == 'double' else 'IEEE 754 binary32'});"
        f" compile without",
        " * floating-point contraction (-ffp-contract=off, no -ffast-math) to compute what",
        " * the simulations computed.",
        " * Generated code: do not edit; export again instead.", " */"]
    header = "\n".join(head_comment + [
        f"#ifndef MC_{up}_H", f"#define MC_{up}_H", "", "#ifdef __cplusplus",
        'extern "C" {', "#endif", "",
        f"#define {up}_N_PARAMS {n_p}", f"#define {up}_N_STATE {n_s}",
        f"#define {up}_N_SIGNALS {len(sig_rows)}", ""] + types + protos + [
        "", "#ifdef __cplusplus", "}", "#endif", "", f"#endif /* MC_{up}_H */", ""])
    cdef = "\n".join([line for line in types + protos
                      if not line.lstrip().startswith(("/*", "*", "/**"))])
    cdef = re.sub(r"/\*.*?\*/", "", cdef)

    # only the helpers the step reaches (type inference may have translated others)
    defs = {re.match(r"static \w+ (mcf_\w+)\(", h).group(1): h for h in law.helpers}
    reach: list[str] = []
    todo = re.findall(r"\b(mcf_\w+)\(", body)
    while todo:
        f = todo.pop()
        if f not in reach:
            reach.append(f)
            todo += re.findall(r"\b(mcf_\w+)\(", defs[f].split("\n", 1)[1])
    helpers = [defs[f] for f in defs if f in reach]
    code = "\n".join([body, *helpers])
    used = [f for f in ("mc_min", "mc_max", "mc_mini", "mc_maxi", "mc_iabs") if f + "(" in code]
    minmax = {"mc_min": f"static {T} mc_min({T} a, {T} b) {{ return (b < a) ? b : a; }}",
              "mc_max": f"static {T} mc_max({T} a, {T} b) {{ return (b > a) ? b : a; }}",
              "mc_mini": "static int64_t mc_mini(int64_t a, int64_t b) "
                         "{ return (b < a) ? b : a; }",
              "mc_maxi": "static int64_t mc_maxi(int64_t a, int64_t b) "
                         "{ return (b > a) ? b : a; }",
              "mc_iabs": "static int64_t mc_iabs(int64_t a) { return a < 0 ? -a : a; }"}
    protos = [h.split("\n", 1)[0] + ";" for h in helpers]
    libm = sorted({f for f in LIBM.values() if re.search(rf"\b{f}f?\(", code)})
    fill = [f"    prm->{r.name} = {_literal(v, T)};" for r, v in zip(param_rows, params,
                                                                      strict=True)]
    fill += [f"    prm->{r.name} = {_literal(v, T)};" for r, v in zip(init_rows, init_state,
                                                                       strict=True)]
    init = [f"    st->{r.name} = prm->init_{r.name};" for r in state_rows] or [
        "    st->unused_ = 0;", "    (void)prm;"]
    unused = [f"    (void){a};" for a in ("t_s", "gap_m", channel_2, "current_A", "reference_m")
              if not re.search(rf"(?<!->)\b{a}\b", body)]
    if not law.writes_signals:
        unused.append("    (void)sig;")
    if not law.writes_state and not re.search(r"\bst->", body):
        unused.append("    (void)st;")
    if not re.search(r"\bprm->|\bP_\[", body):
        unused.append("    (void)prm;")
    step = [f"{T} {cid}_step({cid}_state_t *st, const {cid}_params_t *prm, {T} t_s, {T} gap_m,",
            f"    {T} {channel_2}, {T} current_A, {T} reference_m, {cid}_signals_t *sig)", "{"]
    if law.dynamic_params:
        step.append(f"    const {T} *P_ = (const {T} *)prm;  /* rows by index (all {T}) */")
    step += [f"    {T} cmd_ = 0;", body] + unused + ["    return cmd_;", "}"]
    source = "\n".join(
        head_comment + [f'#include "{cid}.h"', "", "#include <math.h>", "#include <stddef.h>",
                        "#include <stdint.h>", "",
                        "/* every member is a " + T + ": the rows can be read by index */",
                        f"typedef char {cid}_params_layout_check[(sizeof({cid}_params_t) == "
                        f"{n_p + n_s or 1} * sizeof({T})) ? 1 : -1];", ""]
        + [minmax[f] for f in used] + ([""] if used else [])
        + protos + ([""] if protos else [])
        + [h + "\n" for h in helpers]
        + [f"void {cid}_default_params({cid}_params_t *prm)", "{"] + fill + ["}", "",
           f"void {cid}_init({cid}_state_t *st, const {cid}_params_t *prm)", "{"] + init
        + ["}", ""] + step + [""])
    notes = []
    if ctype == "float":
        big = [r.name for r, v in zip(param_rows + init_rows, list(params) + list(init_state),
                                      strict=True) if abs(float(v)) > FLT_MAX]
        if big:
            notes.append(f"float32: {', '.join(big)} beyond the float32 range, written as "
                         f"+-FLT_MAX")
    law.libm = set(libm)
    if libm:
        notes.append(f"its code calls libm ({', '.join(libm)}; on the branches that use it): "
                     f"the C library's rounding may differ from numba's by an ULP or so (the "
                     f"harness bounds it)")
    if "/" in code.replace("/*", "").replace("*/", "") and \
            getattr(kernel, "targetoptions", {}).get("error_model") != "numpy":
        notes.append("the law is compiled with numba's error_model='python': a division by "
                     "zero raises there and gives inf/nan in C (built-in laws use 'numpy')")
    return CSources(name=cid, ctype=T, header=header, source=source, cdef=cdef, law=law,
                    layout=layout, param_rows=param_rows, state_rows=state_rows, notes=notes)
