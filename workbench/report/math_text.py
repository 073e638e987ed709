"""sympy's printed syntax as text a reader reads: ``thetahat_dot`` as θ̂̇, ``x**2`` as x²,
``Min(a, b)`` as min(a, b), relations as ≤ ≥ ≠ — in a verdict's expression
(:func:`plain_math`) and inside the prose of a reason (:func:`plain_reason`), HTML-escaped.
"""

from __future__ import annotations

import html
import re

__all__ = ["plain_math", "plain_reason"]

_GREEK = {"theta": "θ", "lam": "λ", "lambda": "λ", "tau": "τ", "alpha": "α", "zeta": "ζ",
          "omega": "ω", "delta": "δ", "Delta": "Δ", "pi": "π"}
#: Suffixes of sympy names that are accents: ``thetadot`` θ̇, ``thetatilde`` θ̃, ``thetahat``
#: θ̂ (combining characters), also as a subscript (``thetahat_dot`` θ̂̇).
_ACCENTS = {"dot": "\u0307", "tilde": "\u0303", "hat": "\u0302"}
_RELATIONS = {"<=": "≤", ">=": "≥", "!=": "≠", "==": "=", "<": "&lt;", ">": "&gt;"}
_FUNCTIONS = {"Ne": "≠", "Eq": "=", "Le": "≤", "Ge": "≥", "Lt": "<", "Gt": ">"}
#: Functions of sympy's printed syntax with a form of their own (:func:`_special`).
_SPECIAL = ("Integral", "Min", "Max", "sqrt", "Abs", *_FUNCTIONS)
_TOKEN = (r"[A-Za-z_][A-Za-z0-9_]*|\d+(?:\.\d*)?(?:e[-+]?\d+)?|\*\*|<=|>=|!=|==|'[^']*'|\s+|.")


def _glyph(word: str) -> str | None:
    """``theta`` → θ, ``thetadot`` → θ̇, ``zdot`` → ż, ``Deltau`` → Δu, ``oo`` → ∞; ``None``
    for a name that is not one of these."""
    if word in _GREEK:
        return _GREEK[word]
    if word == "oo":
        return "∞"
    for suffix, mark in _ACCENTS.items():
        base = word[:-len(suffix)]
        if word.endswith(suffix) and base:
            # A Greek base (thetahat), or one letter with "dot" (zdot): not "that", "what".
            inner = _glyph(base) or (base if len(base) == 1 and suffix == "dot" else None)
            if inner:
                return inner + mark
    for greek in ("Delta", "delta"):  # Deltau = Δu (one letter after the Greek name)
        rest = word[len(greek):]
        if word.startswith(greek) and len(rest) == 1 and rest.isalpha():
            return _GREEK[greek] + rest
    return None


def _symbol(name: str) -> str:
    """``theta_max`` → θ<sub>max</sub>, ``k1`` → k<sub>1</sub>, ``thetahat_dot`` → θ̂̇,
    ``z_u_past`` → z<sub>u,past</sub> (HTML)."""
    base, _, sub = name.partition("_")
    if sub in _ACCENTS:
        base, sub = base + sub, ""
    if not sub and (m := re.fullmatch(r"([A-Za-z]+?)(\d+)", name)) and m[1] not in _GREEK:
        base, sub = m[1], m[2]
    text = html.escape(_glyph(base) or base)
    sub = ",".join(html.escape(_glyph(part) or part) for part in sub.split("_")) if sub else ""
    return f"<i>{text}</i>" + (f"<sub>{sub}</sub>" if sub else "")


def _matching(text: str, opening: int) -> int:
    """Index of the bracket closing the one at ``opening`` (``len(text)`` if none)."""
    depth = 0
    for i in range(opening, len(text)):
        if text[i] in "([":
            depth += 1
        elif text[i] in ")]":
            depth -= 1
            if depth == 0:
                return i
    return len(text)


def _arguments(text: str) -> list[str]:
    """The top-level comma-separated arguments of ``text``."""
    out, depth, start = [], 0, 0
    for i, char in enumerate(text):
        if char in "([":
            depth += 1
        elif char in ")]":
            depth -= 1
        if char == "," and depth == 0:
            out.append(text[start:i].strip())
            start = i + 1
    return [*out, text[start:].strip()]


def _special(name: str, args: list[str]) -> str:
    """A function of :data:`_SPECIAL` in plain notation."""
    r = _render
    if name == "Integral" and len(args) == 2 and args[1].startswith("("):
        var, *limits = _arguments(args[1][1:-1])
        bounds = (f"<sub>{r(limits[0])}</sub><sup>{r(limits[1])}</sup>"
                  if len(limits) == 2 else "")
        return f"∫{bounds} {r(args[0])} d{r(var)}"
    if name in _FUNCTIONS and len(args) == 2:
        return f"{r(args[0])} {_FUNCTIONS[name]} {r(args[1])}".replace(" <", " &lt;").replace(
            " >", " &gt;")
    if name == "sqrt" and len(args) == 1:
        return f"√({r(args[0])})"
    if name == "Abs" and len(args) == 1:
        return f"|{r(args[0])}|"
    return f"{name.lower()}(" + ", ".join(r(a) for a in args) + ")"  # Min, Max


def _render(text: str) -> str:
    """sympy's printed syntax as HTML in plain symbols (spaces kept as spaces)."""
    out = []
    tokens = re.findall(_TOKEN, text)
    i, at = 0, 0
    while i < len(tokens):
        token = tokens[i]
        if token in _SPECIAL and i + 1 < len(tokens) and tokens[i + 1] == "(":
            opening = at + len(token)
            close = _matching(text, opening)
            out.append(_special(token, _arguments(text[opening + 1:close])))
            consumed = text[at:close + 1]
            at = close + 1
            # Skip the tokens of the consumed text.
            while consumed:
                consumed = consumed[len(tokens[i]):]
                i += 1
            continue
        if token == "**" and i + 1 < len(tokens) and re.fullmatch(r"\w+", tokens[i + 1]):
            nxt = tokens[i + 1]
            out.append(f"<sup>{_symbol(nxt) if nxt[0].isalpha() else html.escape(nxt)}</sup>")
            at += len(token) + len(nxt)
            i += 2
            continue
        if token in ("And", "Or"):
            out.append(token.lower())
        elif token.startswith("'") and token.endswith("'") and len(token) > 1:
            out.append(_symbol(token[1:-1]) if re.fullmatch(r"[A-Za-z]\w*", token[1:-1])
                       else html.escape(token))
        elif re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", token):
            out.append(_symbol(token))
        elif token in _RELATIONS:
            out.append(_RELATIONS[token])
        elif token == "**":
            out.append("^")
        else:
            out.append({"*": "·", "-": "−"}.get(token, html.escape(token)))
        at += len(token)
        i += 1
    return "".join(out)


def plain_math(text: str | None) -> str:
    """A condition in sympy's printed syntax (``k1 >= 1/4 - 2*theta_max``, ``Ne(lam, 0)``,
    ``Eq(thetadot, 0)``) as HTML math in plain symbols (k₁ ≥ 1/4 − 2·θ_max, λ ≠ 0, θ̇ = 0).

    A tokenizer, not a parser: nothing is evaluated, and what it does not recognise is
    shown as written (escaped). Spaces become non-breaking (a condition stays on a line).
    """
    if not text:
        return ""
    return _render(str(text)).replace(" ", "&nbsp;").replace("&nbsp;&nbsp;", "&nbsp;")


# --- expressions inside the reasons ------------------------------------------------------

_BINARY_SPACED = (" + ", " - ", " >= ", " <= ", " != ", " == ", " < ", " > ")


def _identifier_at(text: str, i: int) -> int | None:
    m = re.compile(r"[A-Za-z][A-Za-z0-9_]*").match(text, i)
    if not m:
        return None
    end = m.end()
    if text[end:end + 1] == "-" and text[end + 1:end + 2].isalpha():
        return None  # a hyphenated word (sign-indefinite, eq14-alpha)
    return end


def _atom(text: str, i: int) -> int | None:
    """End of the operand of sympy's printed syntax starting at ``i``, or ``None``."""
    if i >= len(text):
        return None
    if text[i] in "([":
        end = _args_end(text, i + 1, ")" if text[i] == "(" else "]")
        return end
    if text[i] == "'":
        m = re.compile(r"'[A-Za-z]\w*'").match(text, i)
        return m.end() if m else None
    m = re.compile(r"\d+(?:\.\d+)?(?:e[-+]?\d+)?").match(text, i)
    if m:
        return None if re.match(r"[A-Za-z_]", text[m.end():m.end() + 1]) else m.end()
    end = _identifier_at(text, i)
    if end is not None and text[end:end + 1] == "(":
        return _args_end(text, end + 1, ")")
    return end


def _args_end(text: str, i: int, closing: str) -> int | None:
    """After ``expr (", " expr)*`` and ``closing`` from ``i``, or ``None``."""
    while True:
        end = _expression(text, i)
        if end is None:
            return None
        if text.startswith(", ", end):
            i = end + 2
        elif text.startswith(",", end):
            i = end + 1
        elif text.startswith(closing, end):
            return end + 1
        else:
            return None


def _expression(text: str, i: int) -> int | None:
    """End of the longest expression of sympy's printed syntax starting at ``i`` (binary
    ``+ - < > <= >= == !=`` between single spaces, ``* / **`` without, unary ``-``)."""
    if text.startswith("-", i) and not text.startswith("- ", i):
        i += 1
    end = _atom(text, i)
    if end is None:
        return None
    while True:
        for op in ("**", "*", "/", *_BINARY_SPACED):
            if text.startswith(op, end):
                start = end + len(op)
                if text.startswith("-", start) and op in _BINARY_SPACED[2:]:
                    start += 1  # a negative right side of a relation
                following = _atom(text, start)
                if following is not None:
                    end = following
                    break
        else:
            return end


def _is_math(span: str) -> bool:
    """Whether an expression span is sympy syntax to render, not a plain word or number."""
    if re.search(r"\*|/|\[|[<>=]=|!=| [<>] ", span):
        return True
    for name in re.findall(r"[A-Za-z][A-Za-z0-9_]*", span):
        if name.startswith("eq") and name[2:3].isdigit():
            continue  # a check's id (eq11), not a symbol
        if "_" in name or _glyph(name) or re.fullmatch(r"[A-Za-z]\d+", name) \
                or (name in _SPECIAL and f"{name}(" in span):  # Eq(…), not "Eq. 12"
            return True
    return False


def plain_reason(text: str | None) -> str:
    """A verdict's reason (prose with expressions in sympy's printed syntax) as HTML: the
    prose escaped, each expression (``-e1**2*k1 + theta*J**2``, ``Integral(u(s), (s, t -
    tau, t))``, ``Min(-2, k1 - theta_max)``, ``['z_u', 'zdot_u']``, ``thetadot``) in
    plain symbols as :func:`plain_math` renders them.

    An expression is found by the layout sympy prints (binary ``+``/``-`` between single
    spaces, ``*``, ``/``, ``**`` without), starting at a word boundary; a check's id
    (``eq14-alpha``) and a hyphenated word are prose.
    """
    if not text:
        return ""
    text = _without_glossary(str(text))
    out, prose, i = [], [], 0

    def flush() -> None:
        words = html.escape("".join(prose))
        out.append(words.replace(" &lt;= ", " ≤ ").replace(" &gt;= ", " ≥ "))
        prose.clear()
    while i < len(text):
        # A word boundary: not inside a word, nor after the hyphen of one (eq14-alpha).
        boundary = i == 0 or not (text[i - 1].isalnum() or text[i - 1] in "_'"
                                  or (text[i - 1] == "-" and i > 1 and text[i - 2].isalnum()))
        end = _expression(text, i) if boundary and (text[i].isascii() and (
            text[i].isalnum() or text[i] in "-([")) else None
        if end is not None and end > i and _is_math(text[i:end]):
            flush()
            out.append(_render(text[i:end]))
            i = end
            continue
        prose.append(text[i])
        i += 1
    flush()
    return "".join(out)


def _without_glossary(text: str) -> str:
    """``(thetadot = θ̇, J = ∫u)`` → ``(J = ∫u)``: once the names are rendered, a gloss of
    a name by its own symbol would read θ̇ = θ̇."""

    def entry(m: re.Match) -> str:
        plain = re.sub(r"<[^>]+>", "", _symbol(m[2]))
        redundant = html.unescape(plain) == m[3].strip() and plain != m[2]
        return (m[1] if m[1] == "(" else "") if redundant else m[0]
    text = re.sub(r"(\(|, )([A-Za-z]\w*) = ([^,;()]+?)(?=, |; |\))", entry, text)
    text = re.sub(r"\((?:, |; )", "(", text)
    return re.sub(r" ?\(\)", "", text)
