"""Hand descriptions shipped with gkb, by name."""

from __future__ import annotations

from collections.abc import Callable

from gkb.errors import ConfigError
from gkb.hand import HandModel
from gkb.hands.barrett import barrett_bh8_280

HANDS: dict[str, Callable[[], HandModel]] = {"barrett": barrett_bh8_280}

_cache: dict[str, HandModel] = {}


def _all_hands() -> dict[str, Callable[[], HandModel]]:
    from gkb.plugins import plugin_hands

    return {**plugin_hands(), **HANDS}


def get_hand(name: str) -> HandModel:
    """The hand called ``name``, shipped or from a plugin's ``gkb_hands`` (built once per process)."""
    if name not in _cache:
        hands = HANDS if name in HANDS else _all_hands()
        if name not in hands:
            raise ConfigError(f"unknown hand '{name}'; known: {', '.join(sorted(_all_hands()))}")
        _cache[name] = hands[name]()
    return _cache[name]


def hand_names() -> list[str]:
    return sorted(_all_hands())
