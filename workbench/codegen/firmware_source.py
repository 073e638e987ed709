"""casadi's generated C made firmware-grade: the form the embedded package ships.

casadi's ``CodeGenerator`` writes the controller's and the model's functions from the same
casadi Functions the simulations run (one definition). Its output is generic: a
``casadi_real`` macro that two generated headers define differently (whichever is
included first wins), no include guards, ``CASADI_PREFIX`` machinery whose helper macro
``_CASADI_NAMESPACE_CONCAT`` is a reserved identifier, unused parameters, a ``.c`` file that
does not include its own header, and double-precision literals and ``fmax``/``fmin`` calls
whatever the real type. :func:`firmware_source` turns it into:

* one real type, named by the caller (a ``typedef`` in a header of the package, never a
  macro one can override), and ``casadi_int`` as ``int`` by casadi's own option (the
  token then replaced by ``int``: no ``casadi_int`` macro left to collide);
* include guards and ``extern "C"`` (casadi's) in the header; the ``.c`` file includes its
  header first; every helper ``static`` (casadi's ``static_aux``); no reserved
  identifiers; every unused parameter cast to ``void`` in the generated code itself;
* for ``float``: every floating literal with the ``f`` suffix and every ``math.h`` call in
  its ``f`` form (``fmaxf``, ``sqrtf``, …), so that nothing is computed in double — checked
  here (a double call left is an error) and by the cross-compiled tests
  (``tests/test_firmware.py``: no ``__aeabi_d*`` helper).

The numbers are the same: a decimal literal with the ``f`` suffix is rounded to the nearest
float once, as ``(float)`` of the double literal is up to a double rounding.

Examples
--------
>>> single_precision_literals("a=1.0000000000000001e-05; b=(a*2.); c=a12;")
'a=1.0000000000000001e-05f; b=(a*2.f); c=a12;'
"""

from __future__ import annotations

import re

__all__ = ["CASADI_OPTIONS", "MATH_FUNCTIONS", "firmware_source", "single_precision_literals",
           "unused_parameters_cast"]

#: casadi ``CodeGenerator`` options of the package's generated files.
CASADI_OPTIONS = {"casadi_int": "int", "static_aux": True, "with_export": False}

#: ``math.h`` functions casadi's C may call, each with a single-precision twin ``<name>f``.
MATH_FUNCTIONS = ("acos", "acosh", "asin", "asinh", "atan", "atan2", "atanh", "ceil",
                  "copysign", "cos", "cosh", "erf", "exp", "expm1", "fabs", "floor", "fmax",
                  "fmin", "fmod", "hypot", "log", "log10", "log1p", "pow", "round", "sin",
                  "sinh", "sqrt", "tan", "tanh", "trunc")

# A floating literal: digits with a point (and maybe an exponent), or digits with an
# exponent; not inside an identifier or another number; not already suffixed.
_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")
_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*|\"(?:\\.|[^\"\\])*\"", re.S)
_RESERVED = re.compile(r"\b_[A-Z_]\w*|\b[A-Za-z]\w*__\w*")
_MATH_CALL = re.compile(r"\b(" + "|".join(MATH_FUNCTIONS) + r")\s*\(")
# A function definition's head: return type, name, parameters, then its body's brace.
_DEFINITION = re.compile(r"^(?:static\s+)?(?:const\s+)?[A-Za-z_][\w\s\*]*?\b([A-Za-z_]\w*)"
                         r"\(([^()]*)\)\s*\{", re.M)


def _outside_comments(text: str, change) -> str:
    """``change`` applied to the code of ``text`` between comments and string literals."""
    out, last = [], 0
    for match in _COMMENT.finditer(text):
        out.append(change(text[last:match.start()]))
        out.append(match.group(0))
        last = match.end()
    out.append(change(text[last:]))
    return "".join(out)


def single_precision_literals(code: str) -> str:
    """Every floating literal of C ``code`` (not in comments or strings) suffixed ``f``."""
    return _outside_comments(code, lambda part: _LITERAL.sub(r"\1f", part))


def _single_precision_calls(code: str) -> str:
    return _outside_comments(code, lambda part: _MATH_CALL.sub(
        lambda m: f"{m.group(1)}f(", part))


def _body_end(text: str, start: int) -> int:
    """Index just after the brace closing the one at ``start``."""
    depth = 0
    for i in range(start, len(text)):
        if text[i] == "{":
            depth += 1
        elif text[i] == "}":
            depth -= 1
            if depth == 0:
                return i + 1
    raise ValueError("unbalanced braces in generated C")


def unused_parameters_cast(code: str) -> str:
    """``(void)name;`` at the start of every function body of ``code`` that does not use
    its parameter ``name`` (casadi's calling convention passes ``iw``, ``w`` and ``mem`` to
    every function, used or not)."""
    out, last = [], 0
    for match in _DEFINITION.finditer(code):
        if match.start() < last:
            continue  # inside a body already handled
        brace = match.end() - 1
        end = _body_end(code, brace)
        body = code[brace + 1:end - 1]
        names = []
        for parameter in match.group(2).split(","):
            tokens = re.findall(r"[A-Za-z_]\w*", parameter)
            if tokens and tokens[-1] != "void":
                names.append(tokens[-1])
        unused = [n for n in names if not re.search(rf"\b{n}\b", body)]
        out.append(code[last:brace + 1])
        if unused:
            out.append(" " + " ".join(f"(void){n};" for n in unused))
        out.append(body + "}")
        last = end
    out.append(code[last:])
    return "".join(out)


def _drop_block(text: str, macro: str) -> str:
    """``text`` without casadi's ``#ifndef <macro> / #define <macro> … / #endif``."""
    pattern = re.compile(rf"#ifndef {macro}\n#define {macro} [^\n]*\n#endif\n")
    if not pattern.search(text):
        raise ValueError(f"casadi's generated C has no {macro} definition block (another "
                         "casadi version?)")
    return pattern.sub("", text)


def _drop_prefix_machinery(text: str) -> str:
    # Every helper is static (static_aux), so file-local names need no prefix; the
    # machinery's _CASADI_NAMESPACE_CONCAT is a reserved identifier.
    text = re.sub(r"/\* How to prefix internal symbols \*/\n#ifdef CASADI_CODEGEN_PREFIX\n"
                  r".*?#endif\n", "", text, flags=re.S)
    text = re.sub(r"/\* Add prefix to internal symbols \*/\n(?:#define casadi_\w+ "
                  r"CASADI_PREFIX\(\w+\)\n)*", "", text)
    if "CASADI_PREFIX" in text or "_CASADI" in text:
        raise ValueError("casadi's prefix machinery left in the generated C (another casadi "
                         "version?)")
    return text


def firmware_source(c_text: str, h_text: str, stem: str, real: str, precision: str,
                    real_header: str | None = None) -> tuple[str, str]:
    """``(c, h)``: casadi's generated ``stem.c``/``stem.h`` in the package's form.

    Parameters
    ----------
    c_text, h_text : str
        casadi's output, generated with :data:`CASADI_OPTIONS` (``casadi_int`` = ``int``).
    stem : str
        The files' name (``wb_control_gen``): the include guard and the ``#include``.
    real : str
        The C type every ``casadi_real`` becomes (a type name the header makes known).
    precision : {"float", "double"}
        ``float``: single-precision literals and ``math.h`` calls (and an error if a
        double one is left).
    real_header : str, optional
        A header that defines ``real`` (``#include``d by the generated header).

    Raises
    ------
    ValueError
        For another precision, or casadi output of a shape this function does not know.
    """
    if precision not in ("float", "double"):
        raise ValueError(f"precision must be float or double (got {precision!r})")
    texts = []
    for text in (c_text, h_text):
        text = _drop_block(_drop_block(text, "casadi_real"), "casadi_int")
        text = _drop_prefix_machinery(text)
        text = re.sub(r"\bcasadi_real\b", real, text)
        text = re.sub(r"\bcasadi_int\b", "int", text)
        # casadi's version functions are named <prefix>_casadi_version: no double "_".
        text = re.sub(rf"\b{stem}_+casadi_", f"{stem}_casadi_", text)
        if precision == "float":
            text = _single_precision_calls(single_precision_literals(text))
            left = [m for m in re.findall(r"\b(\w+)\s*\(", _code_only(text))
                    if m in MATH_FUNCTIONS]
            if left:
                raise ValueError(f"double-precision calls left in {stem}: {sorted(set(left))}")
        texts.append(text)
    c_out, h_out = (re.sub(r"\n{3,}", "\n\n", t) for t in texts)
    c_out = unused_parameters_cast(c_out)
    guard = f"{stem.upper()}_H"
    include = f'#include "{real_header}"\n' if real_header else ""
    h_out = (f"#ifndef {guard}\n#define {guard}\n{include}{h_out.rstrip()}\n"
             f"#endif /* {guard} */\n")
    c_out = f'#include "{stem}.h"\n' + c_out
    reserved = sorted(set(_RESERVED.findall(_code_only(c_out + h_out))))
    if reserved:  # C's (_X…, __…) and C++'s (any "__", the header is included from C++)
        raise ValueError(f"reserved identifiers in {stem}: {reserved}")
    return c_out, h_out


def _code_only(text: str) -> str:
    """``text`` without comments, string literals and preprocessor tests of the standard
    (``__cplusplus``, ``__STDC_VERSION__``, which the standard itself defines)."""
    code = _COMMENT.sub(" ", text)
    return re.sub(r"\b__(cplusplus|STDC_VERSION__)\b", " ", code)
