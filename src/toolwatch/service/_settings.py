"""Checks at the HTTP boundary of the JSON a client sends: bodies, settings, monitor files.

Everything here raises a :class:`~toolwatch._errors.ToolwatchError` with one line (the
service answers 4xx), before any of it is stored or used:

- :func:`load_json` parses JSON (malformed: :class:`ToolwatchError`, 400) that has at
  most :data:`MAX_DEPTH` levels of nesting, no ``NaN``/``Infinity`` (nor numbers that
  overflow to them, ``1e999``) and integers within 64 bits (those: :class:`DataError`,
  422); Python's parser would accept the non-finite values and hit its recursion limit
  on deep nesting.
- :func:`check_monitor_settings` takes the valid keywords from the signature of
  :class:`toolwatch.monitor.Monitor` (an unknown key is refused naming the nearest
  valid one), checks the values with the monitor's own parameter check, and bounds the
  sizes that set the teach-in's cost (:data:`MAX_SETTING`).
- :func:`check_operation` checks a whole ``PUT .../operations/{op}`` body.
"""

from __future__ import annotations

import difflib
import inspect
import json
import math
from typing import Any

from toolwatch._errors import DataError, ToolwatchError
from toolwatch.service._auth import check_name

#: Deepest accepted nesting of a JSON body (a monitor file needs 4: lists of matrices).
MAX_DEPTH = 32

#: Largest accepted integer magnitude (SQLite and PostgreSQL store 64-bit integers).
MAX_INT = 2**63 - 1

#: Upper bounds of the monitor settings that size the teach-in's work (the service's
#: limits, far above the paper's values: window 20, run length 7, ARL 100 x 10⁴).
MAX_SETTING: dict[str, int] = {
    "window": 100_000, "run_length": 100_000, "rule_window": 100_000,
    "block_length": 1_000_000, "arl_reps": 100_000, "arl_max_len": 10_000_000,
    "arl_boot": 10_000, "arl_boot_reps": 10_000,
}

#: Most simulated chart steps of the ARL estimate at the end of a teach-in
#: (``arl_reps x arl_max_len``; the defaults give 10⁶).
MAX_ARL_STEPS = 100_000_000

#: Longest teach-in the service accepts: 10⁷ segments (a year and more of 1 s every 5 s)
#: or 10⁸ s.
MAX_TEACH_IN_SEGMENTS = 10_000_000
MAX_TEACH_IN_SECONDS = 1e8

#: The key under which an operation keeps its wear estimate among the monitor settings.
WEAR_KEY = "wear_estimate"


def _constant(name: str) -> Any:
    raise DataError(f"JSON holds {name}; send finite numbers only")


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise DataError(f"JSON number {text[:40]} overflows to infinity; send finite numbers")
    return value


def _int(text: str) -> int:
    value = int(text) if len(text.lstrip("-")) <= 19 else MAX_INT + 1
    if abs(value) > MAX_INT:
        raise DataError(f"JSON integer {text[:40]}{'...' if len(text) > 40 else ''} is out "
                        "of the 64-bit range")
    return value


def json_depth(value: Any) -> int:
    """Nesting depth of a parsed JSON value (a scalar is 0), without recursion.

    Raises :class:`DataError` on a string (key or value) holding a NUL character, which
    PostgreSQL's text and JSON columns refuse.
    """
    deepest = 0
    stack: list[tuple[Any, int]] = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, str):
            if "\x00" in item:
                raise DataError("JSON strings may not hold NUL characters (\\u0000)")
            continue
        if isinstance(item, dict):
            stack.extend((key, depth + 1) for key in item)
            children: Any = item.values()
        elif isinstance(item, list):
            children = item
        else:
            continue
        deepest = max(deepest, depth + 1)
        if deepest > MAX_DEPTH:
            return deepest
        stack.extend((child, depth + 1) for child in children)
    return deepest


def load_json(data: bytes | str, what: str = "the request body",
              max_depth: int = MAX_DEPTH) -> Any:
    """Parse ``data`` as JSON under the limits above; ``what`` names it in the error."""
    try:
        text = data.decode("utf-8") if isinstance(data, bytes) else data
    except UnicodeDecodeError as exc:
        raise DataError(f"{what} is not UTF-8 text (byte {exc.start}); send JSON") from exc
    try:
        value = json.loads(text, parse_constant=_constant, parse_float=_float, parse_int=_int)
    except ToolwatchError as exc:
        raise DataError(f"{what}: {exc}") from None
    except RecursionError:
        raise DataError(f"{what} is nested too deeply; at most {max_depth} levels of "
                        "objects and lists") from None
    except (json.JSONDecodeError, ValueError) as exc:
        raise ToolwatchError(f"{what} is not JSON ({' '.join(str(exc).split())[:200]})"
                             ) from None
    try:
        deepest = json_depth(value)
    except DataError as exc:
        raise DataError(f"{what}: {exc}") from None
    if deepest > max_depth:
        raise DataError(f"{what} is nested too deeply; at most {max_depth} levels of "
                        "objects and lists")
    return value


def monitor_keywords() -> list[str]:
    """The keyword arguments of :class:`toolwatch.monitor.Monitor`, from its signature."""
    from toolwatch.monitor import Monitor

    return [name for name, p in inspect.signature(Monitor).parameters.items()
            if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]


def _unknown(kind: str, key: str, valid: list[str]) -> ToolwatchError:
    near = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
    hint = f"did you mean {near[0]!r}? " if near else ""
    return DataError(f"unknown {kind} {key[:60]!r}; {hint}valid: {', '.join(valid)}")


def check_monitor_settings(settings: object) -> dict[str, Any]:
    """Check ``Monitor`` keyword arguments sent as JSON; return them as a dict.

    The wear estimate (``"wear_estimate"``) may sit among them; it is checked by the
    engine against the extractor's features.
    """
    from toolwatch.monitor import Monitor

    if not isinstance(settings, dict):
        raise DataError(f"monitor settings must be a JSON object of Monitor keyword "
                        f"arguments, got {type(settings).__name__}")
    valid = monitor_keywords()
    kwargs: dict[str, Any] = {}
    for key, value in settings.items():
        if key == WEAR_KEY:
            continue
        if key not in valid:
            raise _unknown("monitor setting", str(key), valid)
        if value is not None and not isinstance(value, str | int | float | bool):
            raise DataError(f"monitor setting {key!r} must be a number, string, boolean or "
                            f"null, got a JSON {'object' if isinstance(value, dict) else 'list'}")
        if isinstance(value, str) and len(value) > 64:
            raise DataError(f"monitor setting {key!r} is a string of {len(value)} characters; "
                            "the valid ones are short names")
        bound = MAX_SETTING.get(key)
        if bound is not None and isinstance(value, int | float) and abs(value) > bound:
            raise DataError(f"monitor setting {key}={value} exceeds the service's limit of "
                            f"{bound}")
        kwargs[key] = value
    _check_arl_work({**Monitor().get_params(), **kwargs})
    try:
        Monitor(**kwargs)._validate_params()
    except ToolwatchError:
        raise
    except (TypeError, ValueError, OverflowError) as exc:
        raise DataError(f"monitor settings cannot be used ({' '.join(str(exc).split())[:200]}"
                        ")") from None
    return dict(settings)


def _check_arl_work(params: dict[str, Any]) -> None:
    """The ARL simulation at the end of a teach-in: at most :data:`MAX_ARL_STEPS` chart
    steps, and as many again for its bootstrap (100 times the defaults)."""
    if not params.get("arl"):
        return
    numbers = [params.get(k) for k in ("arl_reps", "arl_max_len", "arl_boot", "arl_boot_reps")]
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in numbers):
        return  # the monitor's own check names the bad value
    reps, max_len, boot, boot_reps = (int(v) for v in numbers)  # type: ignore[arg-type]
    for name, steps, bound in (("arl_reps x arl_max_len", reps * max_len, MAX_ARL_STEPS),
                               ("arl_boot x arl_boot_reps x arl_max_len",
                                boot * boot_reps * max_len, 10 * MAX_ARL_STEPS)):
        if steps > bound:
            raise DataError(f"monitor settings ask for {steps:.3g} simulated chart steps "
                            f"({name}) at the end of each teach-in; the service's limit "
                            f"is {bound:.0e}")


def check_extractor(config: object) -> dict[str, Any]:
    """Build the feature extractor of ``config`` once, so a bad one fails now with 4xx.

    ``config`` is either a stored extractor configuration (``{"kind": ...}``, as in a
    feature table or monitor file) or the keys of :class:`toolwatch.extract.ExtractConfig`
    (as in ``extract.toml``: ``{"features": "nofrf", "band": [160, 180]}``); an unknown key
    is refused naming the nearest valid one. Returns the stored form the engine keeps.
    """
    from toolwatch.extract import extractor_from_mapping

    if not isinstance(config, dict):
        raise DataError(f"extractor must be a JSON object (a stored extractor with a "
                        f"'kind' key, or extract.toml's keys), got {type(config).__name__}")
    try:
        stored: dict[str, Any] = extractor_from_mapping(config).to_config()
    except ToolwatchError:
        raise
    except (TypeError, ValueError, KeyError, IndexError, OverflowError) as exc:
        raise DataError(f"extractor configuration cannot be used ({type(exc).__name__}: "
                        f"{' '.join(str(exc).split())[:200]})") from None
    return stored


def check_operation(extractor: object, monitor: object, teach_in_segments: object,
                    teach_in_seconds: object, channels: object) -> dict[str, Any]:
    """Check the settings of ``PUT .../operations/{op}`` before the engine stores them.

    Returns the extractor in the stored form (see :func:`check_extractor`).
    """
    stored = check_extractor(extractor)
    check_monitor_settings(monitor)
    if teach_in_segments is not None and (
        isinstance(teach_in_segments, bool) or not isinstance(teach_in_segments, int)
        or not 2 <= teach_in_segments <= MAX_TEACH_IN_SEGMENTS
    ):
        raise DataError(f"teach_in_segments must be an integer from 2 to "
                        f"{MAX_TEACH_IN_SEGMENTS}, got {teach_in_segments!r}")
    if teach_in_seconds is not None and (
        isinstance(teach_in_seconds, bool) or not isinstance(teach_in_seconds, int | float)
        or not math.isfinite(teach_in_seconds)
        or not 0 < teach_in_seconds <= MAX_TEACH_IN_SECONDS
    ):
        raise DataError(f"teach_in_seconds must be a finite number of seconds in (0, "
                        f"{MAX_TEACH_IN_SECONDS:g}], got {teach_in_seconds!r}")
    if channels is not None:
        if not isinstance(channels, list | tuple) or len(channels) != 2:
            raise DataError("channels must name the input and output channel: a list of two "
                            "names")
        for name in channels:
            check_name(str(name), "channel")
    return stored
