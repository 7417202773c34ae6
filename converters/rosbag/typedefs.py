"""Message definitions for one topic: what the bag embeds, else samllm's own (schemas/ros/), on a base store.

rosbags' AnyReader builds one typestore from every embedded definition at once, so one unparsable
definition fails the whole bag, and a bag that embeds any definition loses the default store for all
topics. Here each topic gets its own candidate definitions, and a failure only skips that topic.

Candidates, in order:
- the definition the bag embeds for the topic (ROS 1 always embeds; ROS 2 sqlite3 schema >= 4 and mcap do),
  on top of the base store (ROS 1 Noetic, or the bag's ROS 2 distro, else the latest);
- otherwise samllm's definitions in schemas/ros/<package>/<Type>.msg; `<Type>.ros1.msg` is the wire form of
  ROS 1 and ROS 2 before Humble (shape_msgs/SolidPrimitive without `polygon`, which changes
  derived_object_msgs/Object on the wire). The form is chosen by the topic's type hash when the bag has one,
  then by the bag's distro; the walker's check of the first message decides between the rest.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from typing import Any

from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

PRE_HUMBLE = {"dashing", "eloquent", "foxy", "galactic"}
_STORES = {
    "foxy": Stores.ROS2_FOXY,
    "galactic": Stores.ROS2_GALACTIC,
    "humble": Stores.ROS2_HUMBLE,
    "iron": Stores.ROS2_IRON,
    "jazzy": Stores.ROS2_JAZZY,
    "kilted": Stores.ROS2_KILTED,
    "dashing": Stores.ROS2_DASHING,
    "eloquent": Stores.ROS2_ELOQUENT,
}


class DefinitionError(Exception):
    """A topic's message definition cannot be parsed or does not define the type."""


@cache
def base_fielddefs(ros1: bool, distro: str | None) -> dict[str, Any]:
    """Field definitions of the built-in store: ROS 1 Noetic, or the named ROS 2 distro (else latest)."""
    if ros1:
        return dict(get_typestore(Stores.ROS1_NOETIC).fielddefs)
    return dict(get_typestore(_STORES.get((distro or "").lower(), Stores.LATEST)).fielddefs)


@cache
def samllm_fielddefs(ros1_form: bool) -> dict[str, Any]:
    """Field definitions of every .msg in schemas/ros/ (ROS 1 / pre-Humble forms when `ros1_form`)."""
    root = resources.files("samllm.schemas").joinpath("ros")
    files: dict[str, str] = {}
    for pkg in sorted(root.iterdir(), key=lambda p: p.name):
        if not pkg.is_dir():
            continue
        for f in sorted(pkg.iterdir(), key=lambda p: p.name):
            parts = f.name.split(".")
            if parts[-1] != "msg":
                continue
            name = f"{pkg.name}/msg/{parts[0]}"
            is_ros1 = len(parts) == 3 and parts[1] == "ros1"
            if is_ros1 and ros1_form:
                files[name] = f.read_text(encoding="utf-8")
            elif len(parts) == 2 and (name not in files or not ros1_form):
                files[name] = f.read_text(encoding="utf-8")
    out: dict[str, Any] = {}
    for name, text in files.items():
        out.update(get_types_from_msg(text, name))
    return out


def parse_embedded(msgtype: str, fmt: str, text: str) -> dict[str, Any]:
    """Field definitions from a definition embedded in a bag (`fmt` "msg" or "idl").

    Raises:
        DefinitionError: the text does not parse or does not define `msgtype`.
    """
    try:
        if fmt == "idl":
            sep = "=" * 80 + "\n"
            typs: dict[str, Any] = {}
            if text.startswith(f"{sep}IDL: "):
                for part in text.split(sep)[1:]:
                    typs.update(get_types_from_idl(part.split("\n", 1)[1]))
            else:
                typs.update(get_types_from_idl(text))
        else:
            typs = dict(get_types_from_msg(text, msgtype))
    except Exception as exc:  # rosbags raises several kinds (TypesysError, parser errors, KeyError)
        first = text.strip().splitlines()[0][:60] if text.strip() else ""
        raise DefinitionError(
            f"its message definition does not parse ({exc}); it starts with {first!r}"
        ) from None
    if msgtype not in typs:
        raise DefinitionError(f"its message definition does not define {msgtype}")
    return typs


def candidates(
    msgtype: str, fmt: str, text: str, digest: str, ros1: bool, distro: str | None
) -> list[tuple[str, dict[str, Any]]]:
    """Candidate field-definition sets for a topic, best first, each with a label for messages.

    Raises:
        DefinitionError: the embedded definition does not parse, or nothing defines `msgtype`.
    """
    base = base_fielddefs(ros1, distro)
    if text.strip():
        return [("embedded", {**base, **parse_embedded(msgtype, fmt, text)})]
    forms = [("samllm ROS 1 form", True), ("samllm Humble+ form", False)]
    if not ros1 and (distro or "").lower() not in PRE_HUMBLE:
        forms.reverse()
    out = [(label, {**base, **samllm_fielddefs(form)}) for label, form in forms]
    if msgtype not in out[0][1]:
        raise DefinitionError(f"the bag does not embed a definition of {msgtype} and samllm has none")
    if digest.startswith("RIHS01_") and not ros1:
        matching = [c for c in out if _rihs01(c[1], msgtype) == digest]
        if matching:
            return matching
    return out


def _rihs01(fielddefs: dict[str, Any], msgtype: str) -> str | None:
    try:
        store = get_typestore(Stores.EMPTY)
        store.register(fielddefs)
        return store.hash_rihs01(msgtype)
    except Exception:  # a hash we cannot compute only means we cannot use it to choose
        return None
