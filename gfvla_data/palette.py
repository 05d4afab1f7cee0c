"""The one set of colours of every gfvla figure: `gfvla plot`, `gfvla graph --plot` and the rerun viewer.

* relations: Coupled-Motion blue, Docked green, E-OO red, T-OO orange (the paper figure's tab10 colours);
* hands: the left hand in purples and magentas, the right hand in browns and tans. A hand-object curve takes its
  hand's hue family, one shade per object (neighbouring shades far apart), so a left-hand curve never reads as a
  right-hand one;
* objects: the colour word in their name (`red_cube` is red), grey otherwise;
* object-object pairs: a qualitative list that shares no hue with the relations or the hands.

Colours are "#rrggbb" strings (matplotlib takes them as they are; `rgb` turns them into rerun's tuples). The
table in `docs/viewer.md` lists them.
"""

from __future__ import annotations

from gfvla_data.interactions import COUPLED_MOTION, DOCKED, E_OO, T_OO

RELATION_COLORS = {
    COUPLED_MOTION: "#1f77b4",  # blue
    DOCKED: "#2ca02c",  # green
    E_OO: "#d62728",  # red
    T_OO: "#ff7f0e",  # orange
}
RELATION_LABELS = {COUPLED_MOTION: "Coupled-Motion", DOCKED: "Docked", E_OO: "E-OO", T_OO: "T-OO"}
NO_RELATION_COLOR = "#e0e0e0"

# Per hand, shades from dark to light; the first shade is the hand's own colour (graph node, 3D sphere).
HAND_SHADES = {
    "left": ("#54278f", "#c51b8a", "#9e9ac8", "#7a0177", "#df65b0", "#3f007d"),  # purples to magentas
    "right": ("#8c510a", "#d8b365", "#543005", "#bf812d", "#a6611a", "#dfc27d"),  # browns to tans
}
OO_PAIR_COLORS = ("#17becf", "#bcbd22", "#393b79", "#7f7f7f", "#637939", "#9edae5")

# Colour words a block name may carry, as the simulated block world paints them.
NAMED_COLORS = {
    "red": "#d91f1a",
    "blue": "#1f4dd9",
    "green": "#1aa633",
    "yellow": "#f2cc1a",
    "orange": "#f2801a",
    "purple": "#8c33b3",
    "cyan": "#1abfcc",
    "pink": "#f273a6",
    "brown": "#804d26",
    "black": "#262626",
    "white": "#f2f2f2",
    "grey": "#8c8c8c",
    "gray": "#8c8c8c",
}
UNKNOWN_OBJECT_COLOR = "#969aa0"


def hand_side(hand: str, index: int) -> str:
    """ "left" or "right": from the hand's name where it says so, else by roster order (left first)."""
    name = hand.lower()
    if "left" in name:
        return "left"
    if "right" in name:
        return "right"
    return ("left", "right")[index % 2]


def hand_color(hand: str, index: int) -> str:
    return HAND_SHADES[hand_side(hand, index)][0]


def hand_object_color(hand: str, hand_index: int, object_rank: int) -> str:
    """The curve of (hand, the object_rank-th object of the episode)."""
    shades = HAND_SHADES[hand_side(hand, hand_index)]
    return shades[object_rank % len(shades)]


def object_color(name: str) -> str:
    for word in name.lower().replace("-", "_").split("_"):
        if word in NAMED_COLORS:
            return NAMED_COLORS[word]
    return UNKNOWN_OBJECT_COLOR


def pair_color(rank: int) -> str:
    return OO_PAIR_COLORS[rank % len(OO_PAIR_COLORS)]


def rgb(hex_color: str) -> tuple[int, int, int]:
    return tuple(int(hex_color[i : i + 2], 16) for i in (1, 3, 5))
