"""C of a casadi SX Function evaluated over lanes: many parameter sets per call, vectorised.

:func:`lane_function` writes, from the instruction list of one SX Function (the same
Function whose casadi-generated C the single-run loop calls), a C function that evaluates
it for ``lanes`` independent argument sets in one loop over the lanes::

    static void NAME(int lanes, const double* const* in, double* const* out);

Arguments are in structure-of-arrays layout: element ``r`` of input ``i`` for lane ``j`` is
``in[i][r * lanes + j]`` (rows of lanes, contiguous in the lane), except the inputs named
``shared``, which are the same for every lane (``in[i][r]``). The loop body is straight-
line code — every operation of the Function in the Function's own order, each lane's
intermediates in local variables — so the compiler vectorises it (a lane per SIMD slot)
and every lane computes exactly what the scalar function computes (with the same
floating-point contraction setting: ``-std=c99`` keeps ``-ffp-contract=off``).

Branch-free selects where casadi's C calls a function: ``fmin``/``fmax`` as two selects
with C99's NaN rule (a NaN argument yields the other), ``if_else_zero`` as ``c ? x : 0``;
compiled with ``-fno-trapping-math`` (no FP trap is ever enabled: the results are the same
IEEE operations), gcc if-converts and vectorises them.
Operations without a vector form (``pow``, ``exp``, …) stay calls to ``math.h``: correct,
only not vectorised. An operation this module does not know is a ``ValueError`` naming it
(the caller then runs single lanes).

Examples
--------
>>> import casadi as ca
>>> x = ca.SX.sym("x", 2)
>>> source = lane_function(ca.Function("f", [x], [ca.fmax(x[0], x[1]) * 2]), "f_lanes")
>>> "for (j = 0; j < lanes; ++j)" in source
True
"""

from __future__ import annotations

__all__ = ["lane_function"]


def _operations() -> dict[int, str]:
    """casadi operation code → C template over ``{a}``, ``{b}`` (as casadi's C prints it)."""
    import casadi as ca
    table = {
        "ADD": "({a}+{b})", "SUB": "({a}-{b})", "MUL": "({a}*{b})", "DIV": "({a}/{b})",
        "NEG": "(-{a})", "SQ": "({a}*{a})", "TWICE": "(2.*{a})", "INV": "(1./{a})",
        "ASSIGN": "{a}", "FABS": "fabs({a})", "SQRT": "sqrt({a})", "EXP": "exp({a})",
        "LOG": "log({a})", "POW": "pow({a},{b})", "CONSTPOW": "pow({a},{b})",
        "SIN": "sin({a})", "COS": "cos({a})", "TAN": "tan({a})", "ASIN": "asin({a})",
        "ACOS": "acos({a})", "ATAN": "atan({a})", "SINH": "sinh({a})", "COSH": "cosh({a})",
        "TANH": "tanh({a})", "ASINH": "asinh({a})", "ACOSH": "acosh({a})",
        "ATANH": "atanh({a})", "ATAN2": "atan2({a},{b})", "FLOOR": "floor({a})",
        "CEIL": "ceil({a})", "FMOD": "fmod({a},{b})", "COPYSIGN": "copysign({a},{b})",
        "HYPOT": "hypot({a},{b})", "LOG1P": "log1p({a})", "EXPM1": "expm1({a})",
        "ERF": "erf({a})",
        # Comparisons and logic as selects: no int conversion, no short-circuit jump (both
        # operands are computed anyway), so the vectoriser sees masks.
        "LT": "({a}<{b}?1.:0.)", "LE": "({a}<={b}?1.:0.)", "EQ": "({a}=={b}?1.:0.)",
        "NE": "({a}!={b}?1.:0.)", "NOT": "({a}==0.?1.:0.)",
        "AND": "(({a}!=0.)&({b}!=0.)?1.:0.)", "OR": "(({a}!=0.)|({b}!=0.)?1.:0.)",
        "IF_ELSE_ZERO": "({a}!=0.?{b}:0.)",
        "SIGN": "({a}<0.?-1.:({a}>0.?1.:{a}))",
    }
    return {getattr(ca, f"OP_{name}"): text for name, text in table.items()
            if hasattr(ca, f"OP_{name}")}


def _selects() -> dict[int, str]:
    """casadi's ``fmin``/``fmax`` (C99: a NaN argument yields the other one) as two selects
    through the temporary ``t``: the ordered minimum or maximum, then the NaN rule. One
    select with ``||`` is a branch, and gcc does not if-convert a select that both
    compares ``b`` with itself and with ``a``: this form vectorises (with
    ``-fno-trapping-math``), and is the same function."""
    import casadi as ca
    return {ca.OP_FMIN: "t = ({a}<{b}?{a}:{b}); {o} = ({b}!={b}?{a}:t);",
            ca.OP_FMAX: "t = ({a}>{b}?{a}:{b}); {o} = ({b}!={b}?{a}:t);"}


def _literal(value: float) -> str:
    text = repr(float(value))
    if text in ("inf", "-inf", "nan"):
        return {"inf": "INFINITY", "-inf": "(-INFINITY)", "nan": "NAN"}[text]
    return f"({text})"


def lane_function(function, name: str, shared: tuple[int, ...] = (),
                  outputs: tuple[int, ...] | None = None) -> str:
    """C source of ``function`` over lanes (module docstring).

    Parameters
    ----------
    function : casadi.Function
        An SX Function of dense column inputs and outputs.
    name : str
        The C function's name.
    shared : tuple of int
        Indices of the inputs common to every lane (not laid out per lane).
    outputs : tuple of int, optional
        The outputs to write (default all); the others are not computed (the compiler
        drops what only they need), and ``out[i]`` of an output not written may be any
        pointer.

    Returns
    -------
    str
        A ``static void`` C function (``math.h`` needed).
    """
    import casadi as ca
    if not function.is_a("SXFunction"):
        raise ValueError(f"{function.name()}: lanes need an SX Function")
    sparse = [f"input {i}" for i in range(function.n_in())
              if not function.sparsity_in(i).is_dense()]
    sparse += [f"output {i}" for i in range(function.n_out())
               if not function.sparsity_out(i).is_dense()]
    if sparse:  # rows are nonzeros here: a sparse argument would be misread
        raise ValueError(f"{function.name()}: lanes need dense arguments "
                         f"({', '.join(sparse)} sparse)")
    operations, selects = _operations(), _selects()
    names = {v: k for k, v in vars(ca).items() if k.startswith("OP_") and isinstance(v, int)}
    body = []
    for k in range(function.n_instructions()):
        op = function.instruction_id(k)
        args, outs = function.instruction_input(k), function.instruction_output(k)
        if op == ca.OP_INPUT:
            i, r = args
            where = f"in{i}[{r}]" if i in shared else f"in{i}[{r} * lanes + j]"
            body.append(f"w{outs[0]} = {where};")
        elif op == ca.OP_OUTPUT:
            i, r = outs
            if outputs is None or i in outputs:
                body.append(f"out{i}[{r} * lanes + j] = w{args[0]};")
        elif op == ca.OP_CONST:
            body.append(f"w{outs[0]} = {_literal(function.instruction_constant(k))};")
        elif op in selects:
            body.append(selects[op].format(a=f"w{args[0]}", b=f"w{args[1]}",
                                           o=f"w{outs[0]}"))
        elif op in operations:
            a = f"w{args[0]}"
            b = f"w{args[1]}" if len(args) > 1 else ""
            body.append(f"w{outs[0]} = {operations[op].format(a=a, b=b)};")
        else:
            raise ValueError(f"{function.name()}: casadi operation "
                             f"{names.get(op, op)} has no lane form")
    work = function.sz_w()
    # restrict: the caller's arrays do not overlap, so the lanes may run as SIMD slots.
    declarations = [f"  const double* restrict in{i} = in[{i}];"
                    for i in range(function.n_in())]
    declarations += [f"  double* restrict out{i} = out[{i}];" for i in range(function.n_out())
                     if outputs is None or i in outputs]
    # Every work variable is written before it is read (the instruction list is in order).
    locals_ = ", ".join(f"w{i}" for i in range(work)) if work else ""
    lines = [f"static void {name}(int lanes, const double* const* in, double* const* out) {{",
             *declarations, "  int j;",
             # The lanes are independent (restrict may be lost when this is inlined).
             "#pragma GCC ivdep",
             "  for (j = 0; j < lanes; ++j) {"]
    if locals_:
        lines.append(f"    double {locals_}, t;")
    else:
        lines.append("    double t;")
    lines.append("    (void)t;")
    lines += [f"    {statement}" for statement in body]
    lines += ["  }", "}", ""]
    return "\n".join(lines)
