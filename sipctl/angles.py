"""Safe parsing of numbers and angle expressions such as ``pi/4``, ``-6*pi`` or ``1.5e-3``.

The text is parsed with :mod:`ast` and only a whitelist is evaluated: numeric literals, the
name ``pi``, the binary operators ``+ - * /``, unary ``+``/``-`` and parentheses. Nothing is
ever passed to ``eval`` or ``sympify``; anything else is a :class:`ParameterError`.
"""

from __future__ import annotations

import ast
import math
import operator

from sipctl.errors import ParameterError

MAX_LENGTH = 200  # no sensible angle is longer; keeps pathological input cheap
_BINARY = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv}
_UNARY = {ast.USub: operator.neg, ast.UAdd: operator.pos}
_NAMES = {"pi": math.pi}


def _evaluate(node: ast.AST, text: str) -> float:
    if isinstance(node, ast.Expression):
        return _evaluate(node.body, text)
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return float(node.value)
    if isinstance(node, ast.Name) and node.id in _NAMES:
        return _NAMES[node.id]
    if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
        return _UNARY[type(node.op)](_evaluate(node.operand, text))
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        left, right = _evaluate(node.left, text), _evaluate(node.right, text)
        try:
            return _BINARY[type(node.op)](left, right)
        except ZeroDivisionError:
            raise ParameterError(f"division by zero in {text!r}") from None
    raise ParameterError(f"not a number or pi expression: {text!r} "
                         "(allowed: numbers, pi, + - * /, parentheses)")


def parse_number(value: str | float | int, name: str = "value") -> float:
    """A finite float from a number or a text such as ``pi/4``, ``-6*pi``, ``2*pi``, ``1.5e-3``.

    Raises :class:`ParameterError` (naming ``name``) for anything else, including ``nan``,
    ``inf`` and results that overflow.
    """
    if isinstance(value, bool):
        raise ParameterError(f"{name} must be a number, got {value!r}", name)
    if isinstance(value, int):
        try:
            result = float(value)
        except OverflowError:  # a TOML integer of hundreds of digits
            raise ParameterError(f"{name} is out of range (an integer of about "
                                 f"{round(value.bit_length() * math.log10(2))} digits)", name) from None
    elif isinstance(value, float):
        result = value
    elif isinstance(value, str):
        text = value.strip()
        if not text:
            raise ParameterError(f"{name} must be a number, got an empty string", name)
        if len(text) > MAX_LENGTH:
            raise ParameterError(f"{name}: expression longer than {MAX_LENGTH} characters", name)
        if not text.isascii():  # numbers and pi are ASCII; also keeps undecodable bytes out of ast
            raise ParameterError(f"{name} must be a number or pi expression, got {value!r}", name)
        try:
            tree = ast.parse(text, mode="eval")
        except SyntaxError:
            raise ParameterError(f"{name} must be a number or pi expression, got {value!r}", name) from None
        try:
            result = _evaluate(tree, text)
        except ParameterError as err:
            raise ParameterError(f"{name}: {err}", name) from None
        except (OverflowError, RecursionError):
            raise ParameterError(f"{name}: {value!r} is out of range", name) from None
    else:
        raise ParameterError(f"{name} must be a number, got {value!r}", name)
    if not math.isfinite(result):
        raise ParameterError(f"{name} must be finite, got {value!r}", name)
    return result


def parse_integer(value: str | float | int, name: str = "value", minimum: int | None = None,
                  maximum: int | None = None) -> int:
    """An integer from an ``int`` or a text (``"100"``, ``"1e3"``, or any expression of
    :func:`parse_number` with an integral value); ``"2.7"`` is refused, as are values outside
    ``[minimum, maximum]``."""
    if isinstance(value, bool):
        raise ParameterError(f"{name} must be an integer, got {value!r}", name)
    if isinstance(value, int):
        result = value
    elif isinstance(value, str) and value.strip().lstrip("+-").isdigit() and len(value.strip()) <= MAX_LENGTH:
        result = int(value.strip())
    else:
        number = parse_number(value, name)
        if number != math.floor(number):
            raise ParameterError(f"{name} must be an integer, got {value!r}", name)
        result = int(number)
    if minimum is not None and result < minimum:
        raise ParameterError(f"{name} must be an integer >= {minimum}, got {value!r}", name)
    if maximum is not None and result > maximum:
        raise ParameterError(f"{name} must be an integer <= {maximum}, got {value!r}", name)
    return result


def parse_limit(value, name: str = "value") -> float | None:
    """A bound that may be absent: ``None`` or ``"none"`` for none, else a number
    (:func:`parse_number`): ``--nmpc-tau-bound none``, ``--tau-grid 'none 5 2'``."""
    if value is None or (isinstance(value, str) and value.strip().lower() == "none"):
        return None
    return parse_number(value, name)


def split_values(value) -> list:
    """The values of a setting that takes several: text split at commas and white space
    (``"10 10 1 1"``, ``"0.01,0.01"``), anything else flattened (a number, a list, an array),
    NumPy scalars as Python ones; each still to be parsed (:func:`parse_number`)."""
    if isinstance(value, str):
        return value.replace(",", " ").split()
    import numpy as np

    return [v.item() if isinstance(v, np.generic) else v for v in np.ravel(np.asarray(value, dtype=object))]


def parse_pair(value: str | list | tuple, name: str = "value") -> tuple[float, float]:
    """Two numbers, from ``[a, b]`` (a list, a tuple or a NumPy array) or from text ``"a b"`` /
    ``"a,b"`` (each as in :func:`parse_number`)."""
    if isinstance(value, str):
        parts = value.replace(",", " ").split()
    elif isinstance(value, list | tuple) or getattr(value, "ndim", None) == 1:
        parts = [v.item() if hasattr(v, "item") else v for v in value]  # NumPy scalars as Python numbers
    else:
        raise ParameterError(f"{name} must be two numbers, got {value!r}", name)
    if len(parts) != 2:
        raise ParameterError(f"{name} must be two numbers (e.g. pi/4 -pi/4), got {value!r}", name)
    return parse_number(parts[0], name), parse_number(parts[1], name)


def parse_angles(value: str | list | tuple, name: str, names: tuple[str, ...],
                 model: str = "") -> tuple[float, ...]:
    """One number per configuration coordinate ``names`` (``("theta0", "theta1", "theta2")`` for a
    model with three angles), from a sequence or text as in :func:`parse_pair`; ``model`` names
    the model in the error."""
    n = len(names)
    if isinstance(value, str):
        parts = value.replace(",", " ").split()
    elif isinstance(value, list | tuple) or getattr(value, "ndim", None) == 1:
        parts = [v.item() if hasattr(v, "item") else v for v in value]
    else:
        parts = [value]
    if len(parts) != n:
        whose = f" for model {model}" if model else ""
        shown = " ".join(repr(value).split())  # one line, an array's repr too
        raise ParameterError(f"{name} must be {n} number{'s' if n != 1 else ''}{whose} "
                             f"({' '.join(names)}), got {shown}", name)
    return tuple(parse_number(v, name) for v in parts)


def parse_grid(value, name: str = "grid") -> tuple[int, int]:
    """Two whole numbers >= 1 (``(100, 100)`` or ``"100 100"``), never truncated."""
    parts = value.replace(",", " ").split() if isinstance(value, str) else list(value)
    if len(parts) != 2:
        raise ParameterError(f"{name} must be two integers, got {value!r}", name)
    return parse_integer(parts[0], name, minimum=1), parse_integer(parts[1], name, minimum=1)


MAX_DEGREES = 7200  # 20 turns: beyond it a whole number is not taken for degrees


def pi_text(radians_of_degrees: float) -> str:
    """``d`` degrees as a ``pi`` expression in radians: ``45 -> pi/4``, ``-360 -> -2*pi``."""
    from fractions import Fraction

    f = Fraction(int(radians_of_degrees), 180)
    if f == 0:
        return "0"
    num = "pi" if abs(f.numerator) == 1 else f"{abs(f.numerator)}*pi"
    return ("-" if f < 0 else "") + (num if f.denominator == 1 else f"{num}/{f.denominator}")


def warn_if_degrees(name: str, values) -> None:
    """Warn (:class:`sipctl.errors.DegreesWarning`, one line) when angles look like degrees:
    every value a whole number and every non-zero one beyond ``2 pi`` in magnitude (``--q0 45
    -45``, ``--th0-range -360 360``), with the radians they would be as ``pi`` expressions."""
    import warnings

    from sipctl.errors import DegreesWarning

    v = [float(x) for x in values]
    nonzero = [x for x in v if x != 0]
    if not nonzero or not all(math.isfinite(x) and abs(x) <= MAX_DEGREES and x == int(x) for x in v) or \
            not all(abs(x) > 2 * math.pi for x in nonzero):
        return
    warnings.warn(f"{name} = {[int(x) for x in v]} looks like degrees; sipctl takes radians: those degrees "
                  f"are {' '.join(pi_text(x) for x in v)}", DegreesWarning, stacklevel=3)
