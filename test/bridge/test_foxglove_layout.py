"""The Foxglove layout plots fields that exist, on topics the graph has."""
from __future__ import annotations

import json
import re
from pathlib import Path

from rig_bridge.topics import RIG_TOPIC_TYPES
from rig_bridge.typestore import magbrake_typestore

LAYOUT = Path(__file__).resolve().parents[2] / "config" / "foxglove_rig.json"


def test_every_plotted_path_is_a_field_of_its_topic_type() -> None:
    layout = json.loads(LAYOUT.read_text())
    store = magbrake_typestore()
    paths = [p["value"] for panel in layout["configById"].values() for p in panel.get("paths", [])]
    assert paths
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic in RIG_TOPIC_TYPES, f"{path}: unknown topic"
        name = re.sub(r"\[\d+\]$", "", field)
        fields = [f[0] for f in store.get_msgdef(RIG_TOPIC_TYPES[topic]).fields]
        assert name in fields, f"{path}: {RIG_TOPIC_TYPES[topic]} has no field {name}"
