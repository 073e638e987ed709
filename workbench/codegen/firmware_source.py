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
* only the functions the package calls: casadi's introspection functions of every
  Function (``_incref``, ``_n_in``, ``_name_in``, ``_sparsity_in``, ``_work``, …) and of the
  file (``<stem>_casadi_version``, ``_int_size``, ``_real_size``, named by the file and not
  by the package, so that two packages in one firmware would define them twice) dropped
  with the constants only they read (:func:`entry_points_only`);
* ``casadi_fmax``/``casadi_fmin`` compared inline, with ``fmax``'s value for every pair
  of inputs (NaN included), instead of a library call (:func:`inline_min_max`);
* the MISRA C:2012 form (:func:`misra_form`, ``docs/misra.md``): comparison and logic
  results in ``bool`` registers (no comparison stored in a real, no real used as a
  condition: no ``-Wfloat-equal`` either), result stores braced and tested against
  ``NULL``, one declaration a line, no pre-C99 branch; a statement of another form is an
  error;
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

import math
import re

__all__ = [
    "CASADI_OPTIONS",
    "FP_PRAGMAS",
    "MATH_FUNCTIONS",
    "boolean_registers",
    "c99_only",
    "c_double_literal",
    "c_real_literal",
    "entry_points_only",
    "firmware_source",
    "inline_min_max",
    "misra_form",
    "single_precision_literals",
    "unused_parameters_cast",
]

#: casadi ``CodeGenerator`` options of the package's generated files.
CASADI_OPTIONS = {"casadi_int": "int", "static_aux": True, "with_export": False}

#: The head of every C file of a package: no contraction of ``a*b + c`` into a fused
#: multiply-add, whatever the flags (GCC contracts by default outside ``-std=c99``, e.g.
#: under its default ``gnu17``, and with ``-march`` of a target that has FMA; GCC ignores
#: the standard's pragma but honours its own ``optimize`` one; clang has its own), so that
#: a package computes the same numbers with any flags and on every target as in its
#: verified build; and no loop turned into a ``memset`` call (GCC's
#: ``-ftree-loop-distribute-patterns``): the controller calls no C library function but
#: ``math.h``'s.
FP_PRAGMAS = """/* The same numbers with any compiler flags: no fused multiply-adds (contraction
 * off), and no loop turned into a C library call. */
#if defined(__clang__)
#pragma clang fp contract(off)
#elif defined(__GNUC__)
#pragma GCC optimize ("fp-contract=off", "no-tree-loop-distribute-patterns")
#else
#pragma STDC FP_CONTRACT OFF
#endif
"""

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


def c_double_literal(value: float, what: str) -> str:
    """A C literal that reads back as exactly ``value`` (repr: the shortest round-trip)."""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite for the C package (got {value!r})")
    return repr(value)


def c_real_literal(value: float, what: str, precision: str) -> str:
    """:func:`c_double_literal`'s literal in the package's precision (``f``-suffixed in float:
    rounded once, to the nearest float)."""
    text = c_double_literal(value, what)
    if precision == "float":
        text = text if ("." in text or "e" in text) else text + "."
        return text + "f"
    return text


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


def entry_points_only(c_text: str, h_text: str, keep) -> tuple[str, str]:
    r"""``(c, h)`` without every external function but those named in ``keep``, their
    prototypes, and the ``static const`` arrays no code left reads (casadi's sparsity
    patterns, read by ``_sparsity_in``/``_out`` only).

    Examples
    --------
    >>> c = ("static const int casadi_s0[3] = {1, 1, 1};\nstatic int casadi_f0(int a) {"
    ...      " return a; }\nint f(int a) { return casadi_f0(a); }\n"
    ...      "const int* f_sparsity_in(int i) { (void)i; return casadi_s0; }\n")
    >>> h = "int f(int a);\nconst int* f_sparsity_in(int i);\n#define f_SZ_ARG 1\n"
    >>> c2, h2 = entry_points_only(c, h, {"f"})
    >>> print(c2, h2, sep="--\n", end="")
    static int casadi_f0(int a) { return a; }
    int f(int a) { return casadi_f0(a); }
    --
    int f(int a);
    #define f_SZ_ARG 1
    """
    keep = set(keep)
    out, last, dropped = [], 0, []
    for match in _DEFINITION.finditer(c_text):
        if match.start() < last:
            continue
        end = _body_end(c_text, match.end() - 1)
        head = match.group(0)
        if not head.startswith("static") and match.group(1) not in keep:
            out.append(c_text[last:match.start()])
            dropped.append(match.group(1))
            last = end + (c_text[end:end + 1] == "\n")
    out.append(c_text[last:])
    c_text = "".join(out).replace("/* Configuration this file was compiled with */\n", "")
    missing = keep - set(_defined_names(c_text))
    if missing:
        raise ValueError(f"casadi's generated C defines no {sorted(missing)}")
    for name in dropped:
        h_text = re.sub(rf"^[^\n#]*\b{name}\([^;]*\);\n", "", h_text, flags=re.M)
    for name in re.findall(r"^static const \w+ (\w+)\[", c_text, flags=re.M):
        if len(re.findall(rf"\b{name}\b", _code_only(c_text))) == 1:  # its definition
            c_text = re.sub(rf"^static const \w+ {name}\[[^;]*;\n", "", c_text, flags=re.M)
    return re.sub(r"\n{3,}", "\n\n", c_text), h_text


def _defined_names(text: str):
    return [m.group(1) for m in _DEFINITION.finditer(text)]


#: casadi's ``casadi_fmax``/``casadi_fmin`` (a call of ``fmax``/``fmin``, which newlib
#: implements with two ``__fpclassify`` calls: 31 instructions a call on a Cortex-M4F)
#: as the comparison newlib's makes, inline: the same value for every pair of inputs — a
#: NaN operand gives the other one, equal operands give ``y`` — without a call.
_MIN_MAX = {"casadi_fmax": ">", "casadi_fmin": "<"}


def inline_min_max(code: str) -> str:
    r"""casadi's ``casadi_fmax``/``casadi_fmin`` helpers of ``code`` with bodies that
    compare inline (see :data:`_MIN_MAX`) instead of calling ``fmax``/``fmin``.

    Examples
    --------
    >>> print(inline_min_max("static double casadi_fmax(double x, double y) {\n"
    ...                      "#if A\n  return x>y ? x : y;\n#else\n  return fmax(x, y);"
    ...                      "\n#endif\n}\n"))
    static double casadi_fmax(double x, double y) {
      return (isnan(y) || (x > y)) ? x : y;
    }
    <BLANKLINE>
    """
    for name, relation in _MIN_MAX.items():
        code = re.sub(rf"(static \w+ {name}\(\w+ x, \w+ y\) \{{)\n.*?\n\}}\n",
                      rf"\1\n  return (isnan(y) || (x {relation} y)) ? x : y;\n}}\n", code,
                      flags=re.S)
    return code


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
                    real_header: str | None = None, keep=None) -> tuple[str, str]:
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
    keep : iterable of str, optional
        The functions the package calls (the generated Functions' names): every other
        external function is dropped (:func:`entry_points_only`). ``None``: all kept.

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
        text = inline_min_max(text)
        if precision == "float":
            text = _single_precision_calls(single_precision_literals(text))
            left = [m for m in re.findall(r"\b(\w+)\s*\(", _code_only(text))
                    if m in MATH_FUNCTIONS]
            if left:
                raise ValueError(f"double-precision calls left in {stem}: {sorted(set(left))}")
        texts.append(text)
    c_out, h_out = (re.sub(r"\n{3,}", "\n\n", t) for t in texts)
    if keep is not None:
        c_out, h_out = entry_points_only(c_out, h_out, keep)
    c_out = unused_parameters_cast(misra_form(c_out, precision))
    guard = f"{stem.upper()}_H"
    include = f'#include "{real_header}"\n' if real_header else ""
    h_out = (f"#ifndef {guard}\n#define {guard}\n{include}{h_out.rstrip()}\n"
             f"#endif /* {guard} */\n")
    c_out = FP_PRAGMAS + f'#include "{stem}.h"\n' + c_out
    reserved = sorted(set(_RESERVED.findall(_code_only(c_out + h_out))))
    if reserved:  # C's (_X…, __…) and C++'s (any "__", the header is included from C++)
        raise ValueError(f"reserved identifiers in {stem}: {reserved}")
    return c_out, h_out


def _code_only(text: str) -> str:
    """``text`` without comments, string literals and preprocessor tests of the standard
    (``__cplusplus``, ``__STDC_VERSION__``, which the standard itself defines, and the
    compilers' own ``__GNUC__``, ``__clang__``)."""
    code = _COMMENT.sub(" ", text)
    return re.sub(r"\b__(cplusplus|STDC_VERSION__|clang__|GNUC__)\b", " ", code)


# ---------------------------------------------------------------- MISRA C:2012 form
#
# casadi writes an SX Function's body as straight-line code, one operation a statement:
# ``aN=(aX<aY);``, ``aN=(aX&&aY);``, ``aN=(!aX);``, ``aN=(aC?aX:0);`` store comparison
# results in reals and use reals as conditions (MISRA C:2012 10.1, 10.3, 14.4; GCC's
# -Wfloat-equal on the implied tests against 0); ``if (res[0]!=0) res[0][0]=a00;`` has
# no braces and tests a pointer against 0 (15.6, 11.9); ``T a00, a01, …;`` declares
# several objects a line (12.3). :func:`misra_form` rewrites every statement of that
# vocabulary, and refuses any other (another casadi version, another kind of Function):
# a statement it does not know is an error, never passed through.

_REGISTER = r"a\d+"
# an operand: a register or a floating literal (casadi inlines some constants: (2.*a11))
_OPERAND = r"(?:a\d+|-?(?:\d+\.\d*|\d+)(?:[eE][+-]?\d+)?f?)"
_STATEMENT = re.compile(rf"^  ({_REGISTER})=(.*);$")
_STORE = re.compile(rf"^  if \(res\[(\d+)\]!=0\) res\[\1\]\[(\d+)\]=({_OPERAND});$")
_ARGUMENT = re.compile(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0")
_BINARY = re.compile(rf"\(({_OPERAND})([-+*/])({_OPERAND})\)")
_COMPARISON = re.compile(rf"\(({_OPERAND})(<=|<|>=|>|==|!=)({_OPERAND})\)")
_LOGIC = re.compile(rf"\(({_OPERAND})(&&|\|\|)({_OPERAND})\)")
_NOT = re.compile(rf"\(!({_OPERAND})\)")
_NEGATION = re.compile(rf"\(-({_REGISTER})\)")
_IF_ELSE_ZERO = re.compile(rf"\(({_OPERAND})\?({_OPERAND}):0\)")
_CALL = re.compile(rf"(\w+)\(({_OPERAND}(?:,{_OPERAND})*)\)")
#: The body of one of casadi's functions of a Function (``casadi_f0``, …).
_LAW_HEAD = re.compile(r"^static int (casadi_f\d+)\(const (\w+)\*\* arg, \2\*\* res, int\* iw, "
                       r"\2\* w, int mem\) \{\n", re.M)
#: casadi's helpers the package's files may contain, as :func:`misra_form` leaves them.
_HELPERS = {
    "casadi_sq": r"static (\w+) casadi_sq\(\1 x\) \{ return x\*x;\}\n",
    "casadi_fmax": r"static (\w+) casadi_fmax\(\1 x, \1 y\) \{\n"
                   r"  return \(isnan\(y\) \|\| \(x > y\)\) \? x : y;\n\}\n",
    "casadi_fmin": r"static (\w+) casadi_fmin\(\1 x, \1 y\) \{\n"
                   r"  return \(isnan\(y\) \|\| \(x < y\)\) \? x : y;\n\}\n",
    "casadi_fabs": r"static (\w+) casadi_fabs\(\1 x\) \{\n  return fabsf?\(x\);\n\}\n",
}
_PRE_C99 = re.compile(r"\{\n/\* Pre-c99 compatibility \*/\n#if __STDC_VERSION__ < 199901L\n"
                      r"[^#]*#else\n([^#]*)#endif\n\}")


def c99_only(code: str) -> str:
    r"""``code`` without casadi's ``/* Pre-c99 compatibility */`` branches of its helpers
    (``casadi_fabs``, …): the C99 branch kept (the package is C99).

    Examples
    --------
    >>> print(c99_only("static double casadi_fabs(double x) {\n/* Pre-c99 compatibility */"
    ...                "\n#if __STDC_VERSION__ < 199901L\n  return x>0 ? x : -x;\n#else\n"
    ...                "  return fabs(x);\n#endif\n}\n"), end="")
    static double casadi_fabs(double x) {
      return fabs(x);
    }
    """
    code = _PRE_C99.sub(r"{\n\1}", code)
    if "__STDC_VERSION__" in code:
        raise ValueError("casadi's generated C has a pre-C99 branch of an unknown form")
    return code


class _Registers:
    """The kind of every register at one point of a straight-line body: ``bool`` (the
    result of a comparison or of logic, in ``bN``) or real (``aN``)."""

    def __init__(self, one: str, zero: str):
        self.one, self.zero = one, zero
        self.boolean: dict[str, bool] = {}

    def _known(self, name: str) -> bool:
        if name not in self.boolean:
            raise ValueError(f"casadi's generated C reads the register {name} before it "
                             "writes it")
        return self.boolean[name]

    def value(self, operand: str) -> str:
        """``operand`` read as a real."""
        if re.fullmatch(_REGISTER, operand) and self._known(operand):
            return f"(b{operand[1:]} ? {self.one} : {self.zero})"
        return operand

    def condition(self, operand: str) -> str:
        """``operand`` read as a condition (C's truth: not equal to 0, NaN true)."""
        if re.fullmatch(_REGISTER, operand) and self._known(operand):
            return f"b{operand[1:]}"
        return f"({operand} != {self.zero})"


def _statement(registers: _Registers, target: str, expression: str) -> tuple[str, bool]:
    """``(C, is_bool)``: casadi's ``target=expression;`` with its registers typed."""
    value, condition = registers.value, registers.condition
    zero = registers.zero
    if m := _ARGUMENT.fullmatch(expression):
        i, j = m.groups()
        return f"{target}=(arg[{i}] != NULL) ? arg[{i}][{j}] : {zero};", False
    if m := _COMPARISON.fullmatch(expression):
        a, op, b = m.groups()
        return f"b{target[1:]}=({value(a)} {op} {value(b)});", True
    if m := _LOGIC.fullmatch(expression):
        a, op, b = m.groups()
        return f"b{target[1:]}=({condition(a)} {op} {condition(b)});", True
    if m := _NOT.fullmatch(expression):
        return f"b{target[1:]}=(!{condition(m.group(1))});", True
    if m := _IF_ELSE_ZERO.fullmatch(expression):
        c, x = m.groups()
        return f"{target}=({condition(c)} ? {value(x)} : {zero});", False
    if m := _BINARY.fullmatch(expression):
        a, op, b = m.groups()
        return f"{target}=({value(a)}{op}{value(b)});", False
    if m := _NEGATION.fullmatch(expression):
        return f"{target}=(-{value(m.group(1))});", False
    if m := _CALL.fullmatch(expression):
        name, operands = m.groups()
        if not (name in _HELPERS or name.rstrip("f") in MATH_FUNCTIONS):
            raise ValueError(f"casadi's generated C calls {name}, which misra_form does "
                             "not know")
        return f"{target}={name}({','.join(value(o) for o in operands.split(','))});", False
    if re.fullmatch(_OPERAND, expression):
        return f"{target}={value(expression)};", False
    raise ValueError(f"casadi's generated C has a statement misra_form does not know: "
                     f"{target}={expression};")


def boolean_registers(body: str, real: str, one: str, zero: str) -> str:
    r"""casadi's straight-line ``body`` (of a ``casadi_f<N>``) with every comparison and
    logic result in a ``bool`` register ``bN``, every register declared on its own line,
    and the result stores braced and tested against ``NULL``.

    A ``bool`` read as a real becomes ``(bN ? one : zero)``, a real read as a condition
    ``(aN != zero)``: C's own conversions, written out, so the numbers are the same.

    Parameters
    ----------
    body : str
        The text between the function's braces, as casadi writes it.
    real : str
        The registers' real type.
    one, zero : str
        1 and 0 as literals of ``real`` (``1.0f``/``0.0f`` in float).

    Raises
    ------
    ValueError
        For a statement outside casadi's vocabulary this function knows.

    Examples
    --------
    >>> body = ("\n  float a0, a1, a2;\n  a0=arg[0]? arg[0][0] : 0;\n  a1=2.f;\n"
    ...         "  a2=(a0<a1);\n  a2=(!a2);\n  a1=(a2?a0:0);\n  a0=(a0+a2);\n"
    ...         "  if (res[0]!=0) res[0][0]=a1;\n  return 0;\n")
    >>> print(boolean_registers(body, "float", "1.0f", "0.0f"), end="")
    <BLANKLINE>
      float a0;
      float a1;
      bool b2;
      a0=(arg[0] != NULL) ? arg[0][0] : 0.0f;
      a1=2.f;
      b2=(a0 < a1);
      b2=(!b2);
      a1=(b2 ? a0 : 0.0f);
      a0=(a0+(b2 ? 1.0f : 0.0f));
      if (res[0] != NULL) { res[0][0]=a1; }
      return 0;
    >>> boolean_registers("  float a0, a1;\n  a0=(a1%a0);\n", "float", "1.0f", "0.0f")
    Traceback (most recent call last):
    ...
    ValueError: casadi's generated C has a statement misra_form does not know: a0=(a1%a0);
    """
    registers = _Registers(one, zero)
    declared: list[str] = []
    real_written, bool_written = set(), set()
    out: list[str | None] = []
    declaration = re.compile(rf"^  {re.escape(real)} ((?:{_REGISTER})(?:, {_REGISTER})*);$")
    for line in body.split("\n"):
        if m := declaration.match(line):
            declared += m.group(1).split(", ")
            if None not in out:
                out.append(None)  # where the declarations go
            continue
        if line.strip() in ("", "return 0;"):
            out.append(line)
        elif m := _STORE.match(line):
            i, j, operand = m.groups()
            out.append(f"  if (res[{i}] != NULL) {{ res[{i}][{j}]={registers.value(operand)}; }}")
        elif m := _STATEMENT.match(line):
            target, expression = m.groups()
            if target not in declared:
                raise ValueError(f"casadi's generated C writes the undeclared register "
                                 f"{target}")
            text, is_bool = _statement(registers, target, expression)
            registers.boolean[target] = is_bool
            (bool_written if is_bool else real_written).add(target)
            out.append("  " + text)
        else:
            raise ValueError(f"casadi's generated C has a statement misra_form does not "
                             f"know: {line.strip()!r}")
    declarations = ([f"  {real} {r};" for r in declared if r in real_written]
                    + [f"  bool b{r[1:]};" for r in declared if r in bool_written])
    if None in out:
        at = out.index(None)
        out[at:at + 1] = declarations
    elif declarations:
        raise ValueError("casadi's generated C declares no registers")
    return "\n".join(out)


def misra_form(code: str, precision: str) -> str:
    """casadi's generated ``code`` (its helpers and the bodies of its functions, after
    :func:`inline_min_max` and, in float, :func:`single_precision_literals`) in a form
    without the MISRA C:2012 findings casadi's style causes (``docs/misra.md``):
    :func:`c99_only`, :func:`boolean_registers` on every ``casadi_f<N>`` body, and
    ``<stdbool.h>``/``<stddef.h>`` included. The same numbers: only C's implicit
    conversions are written out.

    Raises
    ------
    ValueError
        For a helper or a statement this function does not know (another casadi version
        or another kind of Function): nothing is passed through unchecked.
    """
    one, zero = ("1.0f", "0.0f") if precision == "float" else ("1.0", "0.0")
    code = c99_only(code)
    out, last = [], 0
    for match in _LAW_HEAD.finditer(code):
        end = _body_end(code, match.end() - 2)  # the head ends with "{\n"
        out.append(code[last:match.end()])
        out.append(boolean_registers(code[match.end():end - 1], match.group(2), one, zero))
        out.append("}")
        last = end
    out.append(code[last:])
    code = "".join(out)
    for match in re.finditer(r"^static \w+ (casadi_\w+)\(", code, flags=re.M):
        name = match.group(1)
        if re.fullmatch(r"casadi_f\d+", name):
            continue
        if name not in _HELPERS or not re.compile(_HELPERS[name]).match(code, match.start()):
            raise ValueError(f"casadi's generated C has a helper misra_form does not know: "
                             f"{name}")
    if "#include <math.h>\n" not in code:
        raise ValueError("casadi's generated C does not include <math.h>")
    return code.replace("#include <math.h>\n",
                        "#include <math.h>\n#include <stdbool.h>\n#include <stddef.h>\n", 1)
