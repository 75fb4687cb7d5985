"""The type store the bridge reads and writes with: ROS 2 Kilted's standard types plus the
magbrake message types, registered from the ``.msg`` text of the magbrake_msgs package.

No compiled message package is needed for bag work: rosbags serialises from the definitions,
and its RIHS01 hashes match the ones rosidl generates.
"""
from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

from rosbags.typesys import (
    Stores,
    TypesysError,
    get_types_from_idl,
    get_types_from_msg,
    get_typestore,
)
from rosbags.typesys.store import Typestore

from .errors import BagTypeError

if TYPE_CHECKING:
    from rosbags.interfaces import MessageDefinition

__all__ = [
    "MSG_PACKAGE", "find_msg_dir", "fresh_typestore", "magbrake_typestore",
    "registered_magbrake_types", "types_from_definition",
]

MSG_PACKAGE = "magbrake_msgs"


def find_msg_dir() -> Path | None:
    """Where magbrake_msgs' ``.msg`` files are: ``$MAGBRAKE_MSGS_DIR``, the source tree beside
    this package, or ``share/magbrake_msgs/msg`` under an ament prefix. None if nowhere."""
    candidates: list[Path] = []
    if env := os.environ.get("MAGBRAKE_MSGS_DIR"):
        candidates.append(Path(env))
    candidates.append(Path(__file__).resolve().parents[1] / MSG_PACKAGE / "msg")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    candidates += [Path(p) / "share" / MSG_PACKAGE / "msg" for p in prefixes]
    for path in candidates:
        if path.is_dir() and any(path.glob("*.msg")):
            return path
    return None


def _types_from_dir(msg_dir: Path) -> dict:
    types: dict = {}
    for path in sorted(msg_dir.glob("*.msg")):
        name = f"{MSG_PACKAGE}/msg/{path.stem}"
        try:
            types.update(get_types_from_msg(path.read_text(encoding="utf-8"), name))
        except (TypesysError, UnicodeDecodeError) as exc:
            raise BagTypeError(f"{path}: cannot parse message definition: {exc}") from None
    return types


def _build_store(msg_dir: Path | None) -> Typestore:
    store = get_typestore(Stores.ROS2_KILTED)
    if msg_dir is not None:
        store.register(_types_from_dir(msg_dir))
    return store


@lru_cache(maxsize=8)
def _cached_store(msg_dir: str | None) -> Typestore:
    return _build_store(Path(msg_dir) if msg_dir is not None else None)


def fresh_typestore(*, msg_dir: Path | None = None) -> Typestore:
    """A new Kilted + magbrake store of the caller's own, on which it may register types."""
    return _build_store(msg_dir if msg_dir is not None else find_msg_dir())


def types_from_definition(msgtype: str, msgdef: MessageDefinition) -> dict:
    """The types of a definition a bag embeds (``ros2msg`` text with its ``MSG:``
    dependencies, or ``ros2idl``). BagTypeError, in one line, if it cannot be parsed."""
    from rosbags.interfaces import MessageDefinitionFormat

    text = msgdef.data
    if "/srv/" in msgtype and "\n---\n" in f"\n{text}\n":
        raise BagTypeError(f"the bag embeds a service definition (.srv text) as the definition "
                           f"of the message type {msgtype}, which cannot be decoded from it.")
    try:
        if msgdef.format == MessageDefinitionFormat.IDL:
            return get_types_from_idl(text)
        return get_types_from_msg(text, msgtype)
    except (TypesysError, ValueError, KeyError, IndexError) as exc:
        first = next((ln for ln in str(exc).splitlines() if ln.strip()), type(exc).__name__)
        raise BagTypeError(f"the bag's embedded definition of {msgtype} cannot be parsed: "
                           f"{first[:160]}") from None


def magbrake_typestore(*, msg_dir: Path | None = None) -> Typestore:
    """Kilted types plus every ``magbrake_msgs/msg/*`` found in ``msg_dir`` (default:
    :func:`find_msg_dir`). Without magbrake_msgs it is the plain Kilted store.

    Shared and cached: callers must not register further types on it.
    """
    found = msg_dir if msg_dir is not None else find_msg_dir()
    return _cached_store(str(found) if found is not None else None)


def registered_magbrake_types(store: Typestore) -> list[str]:
    """Names of the magbrake types the store knows, sorted."""
    return sorted(t for t in store.fielddefs if t.startswith(f"{MSG_PACKAGE}/"))
