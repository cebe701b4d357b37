"""Molmo pointing: ask where an object is in the camera image and parse the point(s) it answers with.

Molmo answers a prompt such as ``"Point to the cup."`` (:func:`point_prompt`) with one XML-like element,
possibly inside a sentence::

    <point x="61.5" y="40.6" alt="cup">cup</point>
    <points x1="20.1" y1="30.2" x2="70.0" y2="33.3" alt="plates">plates</points>

The coordinates are percentages (0-100) of the image width (``x``) and height (``y``);
:func:`to_pixel` turns one into pixel coordinates. :func:`parse_points` is strict: exactly one such
element with double-quoted attributes, read by name, every coordinate a plain decimal number in
[0, 100]. Anything else, including the prose Molmo answers with when it cannot see the object
("There are no cups in the image."), raises :class:`~perception.errors.PointingError` with the
reason; a point is never guessed. Pure Python: nothing here imports torch.
"""

from __future__ import annotations

import html
import math
import re
from dataclasses import dataclass
from typing import Final

from perception.errors import PointingError

__all__ = [
    "MAX_OBJECT_WORDS_CHARS",
    "MAX_POINT_TEXT_CHARS",
    "PointAnswer",
    "PointingError",
    "parse_points",
    "point_prompt",
    "to_pixel",
]

MAX_POINT_TEXT_CHARS: Final = 2000  # a longer answer is refused unread (a point answer is well under 1000)
MAX_OBJECT_WORDS_CHARS: Final = 100  # the longest object description :func:`point_prompt` accepts, after sanitising
_PCT_MIN: Final = 0.0
_PCT_MAX: Final = 100.0

# Any start or end tag named point / points (not <pointer>, <point_x>, ...): used to count elements.
_TAG: Final = re.compile(r"<(?P<end>/?)(?P<name>points?)(?![\w-])")
_START_TAG: Final = re.compile(r"<(?P<name>points?)(?P<attrs>[^<>]*)>")
_END_TAG: Final = re.compile(r"</(?P<name>points?)\s*>")
_ATTR: Final = re.compile(r'\s+(?P<name>[A-Za-z_][\w-]*)="(?P<value>[^"<>]*)"')
_INDEXED: Final = re.compile(r"(?P<axis>[xy])(?P<index>[0-9]+)")
_DECIMAL: Final = re.compile(r"-?[0-9]+(?:\.[0-9]+)?")
_NON_FINITE: Final = frozenset({"nan", "inf", "infinity"})


@dataclass(frozen=True)
class PointAnswer:
    """One parsed pointing answer.

    Attributes:
        points: [%] ``(x, y)`` of each point, percentages of the image width and height, in the
            answer's order (``x1, y1`` first); at least one.
        alt: the element's ``alt`` attribute (what the model says it pointed at), ``""`` when absent.
        raw_text: the model's answer, verbatim.
    """

    points: tuple[tuple[float, float], ...]
    alt: str
    raw_text: str


def parse_points(text: str) -> PointAnswer:
    """Parse Molmo's answer to a pointing prompt.

    Args:
        text: the model's decoded answer (only the newly generated tokens), verbatim. Whitespace or
            a sentence around the element is allowed.

    Returns:
        The point(s) of the one ``<point x=".." y="..">`` or ``<points x1=".." y1=".." ...>`` element.

    Raises:
        PointingError: the answer is longer than :data:`MAX_POINT_TEXT_CHARS`, has no such element
            (e.g. a prose refusal), has more than one, or has a malformed one: a start tag without
            an end tag, attributes that are not ``name="value"``, an unknown or duplicate attribute,
            a missing coordinate, indices that do not run 1..N, or a coordinate that is not a
            decimal number in [0, 100]. The reason says which.
    """
    if len(text) > MAX_POINT_TEXT_CHARS:
        raise PointingError(f"answer is {len(text)} characters long, more than {MAX_POINT_TEXT_CHARS}")
    tags = list(_TAG.finditer(text))
    starts = [t for t in tags if not t.group("end")]
    ends = [t for t in tags if t.group("end")]
    if not starts:
        if ends:
            raise PointingError(f"</{ends[0].group('name')}> end tag without a start tag in {_snippet(text)}")
        raise PointingError(f"no <point> or <points> element in the answer: {_snippet(text)}")
    if len(starts) > 1:
        raise PointingError(f"{len(starts)} point elements in the answer, expected exactly one: {_snippet(text)}")
    name = starts[0].group("name")
    start = _START_TAG.match(text, starts[0].start())
    if start is None:
        raise PointingError(f"unclosed <{name}> start tag (no '>'): {_snippet(text[starts[0].start():])}")
    if not ends:
        raise PointingError(f"unclosed <{name}> element (no </{name}>): {_snippet(text[start.start():])}")
    if len(ends) > 1:
        raise PointingError(f"{len(ends)} end tags for one <{name}> element: {_snippet(text)}")
    end_at = ends[0].start()
    if end_at < start.end():
        raise PointingError(f"</{ends[0].group('name')}> end tag before the <{name}> start tag: {_snippet(text)}")
    end = _END_TAG.match(text, end_at)
    if end is None or end.group("name") != name:
        raise PointingError(f"<{name}> element not closed by </{name}>: {_snippet(text[start.start():])}")
    if any(c in text[start.end():end_at] for c in "<>"):
        raise PointingError(f"markup inside the <{name}> element: {_snippet(text[start.start():end.end()])}")
    attrs = _attributes(name, start.group("attrs"))
    alt = html.unescape(attrs.pop("alt", ""))
    points = _single_point(attrs) if name == "point" else _indexed_points(attrs)
    return PointAnswer(points=points, alt=alt, raw_text=text)


def to_pixel(point_pct: tuple[float, float], width: int, height: int) -> tuple[float, float]:
    """Pixel coordinates of a point given in percent of the image size.

    Pixel centres are at integer coordinates: pixel ``(0, 0)`` covers [-0.5, 0.5) in both axes, so
    0 % maps to -0.5 (the image's left / top edge) and 100 % to ``width - 0.5`` / ``height - 0.5``
    (its right / bottom edge).

    Args:
        point_pct: [%] ``(x, y)``, percentages of the image width and height, each in [0, 100].
        width: [px] image width, > 0.
        height: [px] image height, > 0.

    Returns:
        [px] ``(u, v)`` with ``u = x / 100 * width - 0.5`` and ``v = y / 100 * height - 0.5``.

    Raises:
        ValueError: a non-positive size, or a coordinate that is not a finite number in [0, 100].
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width} x {height}")
    x, y = point_pct
    for axis, value in (("x", x), ("y", y)):
        if not (math.isfinite(value) and _PCT_MIN <= value <= _PCT_MAX):
            raise ValueError(f"{axis} = {value!r} is not a percentage in [0, 100]")
    return x / 100.0 * width - 0.5, y / 100.0 * height - 0.5


def point_prompt(object_words: str) -> str:
    """The pointing prompt for an object: ``"Point to the {object}."``.

    The words are sanitised first: letters, digits, spaces and hyphens are kept, every other
    character (punctuation, quotes, markup, line breaks) becomes a space, runs of spaces become
    one, and spaces and hyphens at either end are dropped.

    Args:
        object_words: what to point to, e.g. ``"red cup"``.

    Returns:
        The prompt, e.g. ``"Point to the red cup."``.

    Raises:
        ValueError: nothing is left after sanitising, or more than :data:`MAX_OBJECT_WORDS_CHARS` is.
    """
    kept = "".join(c if c.isalpha() or c.isdecimal() or c == "-" else " " for c in object_words)
    words = " ".join(kept.split()).strip(" -")
    if not words:
        raise ValueError(f"no object to point to in {object_words!r} (letters, digits, spaces and hyphens only)")
    if len(words) > MAX_OBJECT_WORDS_CHARS:
        raise ValueError(f"object description is {len(words)} characters long, more than {MAX_OBJECT_WORDS_CHARS}")
    return f"Point to the {words}."


def _snippet(text: str, limit: int = 80) -> str:
    """``text`` quoted for an error message, cut to ``limit`` characters."""
    return repr(text) if len(text) <= limit else repr(text[:limit]) + "..."


def _attributes(name: str, source: str) -> dict[str, str]:
    """The ``name="value"`` attributes of a start tag (``source``: the text between the name and ``>``)."""
    attrs: dict[str, str] = {}
    pos = 0
    while (m := _ATTR.match(source, pos)) is not None:
        key = m.group("name")
        if key in attrs:
            raise PointingError(f"duplicate attribute {key!r} in the <{name}> start tag")
        attrs[key] = m.group("value")
        pos = m.end()
    if source[pos:].strip():
        raise PointingError(f'malformed attributes in the <{name}> start tag (expected name="value"): '
                            f"{_snippet(source.strip())}")
    return attrs


def _single_point(attrs: dict[str, str]) -> tuple[tuple[float, float], ...]:
    """The one point of a ``<point>`` element (its attributes other than ``alt``: exactly ``x`` and ``y``)."""
    for key in attrs:
        if key not in ("x", "y"):
            raise PointingError(f"unexpected attribute {key!r} in <point> (its coordinates are x and y)")
    if "x" not in attrs and "y" not in attrs:
        raise PointingError("<point> has no coordinates (x and y)")
    for have, need in (("x", "y"), ("y", "x")):
        if need not in attrs:
            raise PointingError(f"<point> has {have} but no {need}")
    return ((_coordinate("x", attrs["x"]), _coordinate("y", attrs["y"])),)


def _indexed_points(attrs: dict[str, str]) -> tuple[tuple[float, float], ...]:
    """The points of a ``<points>`` element (its attributes other than ``alt``: ``x1, y1 .. xN, yN``)."""
    axes: dict[str, dict[int, str]] = {"x": {}, "y": {}}
    for key, value in attrs.items():
        m = _INDEXED.fullmatch(key)
        if m is None:
            raise PointingError(f"unexpected attribute {key!r} in <points> (its coordinates are x1, y1, x2, y2, ...)")
        index = m.group("index")
        if index.startswith("0"):
            raise PointingError(f"attribute {key!r} in <points>: indices count from 1, without leading zeros")
        axes[m.group("axis")][int(index)] = value
    xs, ys = axes["x"], axes["y"]
    if not xs and not ys:
        raise PointingError("<points> has no coordinates (x1, y1, ...)")
    for have, need, have_axis, need_axis in (("x", "y", xs, ys), ("y", "x", ys, xs)):
        for i in sorted(have_axis):
            if i not in need_axis:
                raise PointingError(f"<points> has {have}{i} but no {need}{i}")
    for i in range(1, len(xs) + 1):
        if i not in xs:
            raise PointingError(f"<points> indices must run 1..N without gaps: x{i} missing, highest is x{max(xs)}")
    return tuple((_coordinate(f"x{i}", xs[i]), _coordinate(f"y{i}", ys[i])) for i in range(1, len(xs) + 1))


def _coordinate(key: str, value: str) -> float:
    """One coordinate attribute's value as a percentage: a plain decimal number in [0, 100]."""
    if _DECIMAL.fullmatch(value) is None:
        kind = "not finite" if value.strip().lower().lstrip("+-") in _NON_FINITE else "not a decimal number"
        raise PointingError(f"coordinate {key}={value!r} is {kind}")
    number = float(value)
    if not (math.isfinite(number) and _PCT_MIN <= number <= _PCT_MAX):
        raise PointingError(f"coordinate {key}={value!r} is outside [0, 100] percent")
    return 0.0 if number == 0 else number  # "-0" reads as 0.0, not -0.0
