"""The paper's published numbers (Chen et al., "Neural Task Planning with And-Or Graph
Representations"), copied from its LaTeX tables, so that `aogplan bench` can print ours
beside them. Percentages. The paper's numbers come from its own dataset (1,284 real images),
ours from the synthetic household benchmark: the comparison is of shape, not of value.

The numbers are data, kept in paper_tables.json (one row of a table per line); this module
names them:

- TABLE_I_ACTIONS, TABLE_I_OBJECTS: Table I, per class (ACTION_CLASSES, OBJECT_CLASSES),
  then overall (the last number);
- TABLE_II: mean accuracy over the atomic actions;
- TABLE_III: sequence accuracy, tasks 1-12, then overall;
- TABLE_IV: the unseen tasks 13, 14, 15, then overall; AOG_LSTM_UNSEEN: the text of §VI-D,
  the AOG-LSTM itself on the unseen tasks;
- TABLE_V: the AOG-LSTM and the Action-LSTM, with and without the augmented set;
- TABLE_VI: curriculum learning;
- TABLE_VII: action and object predicted independently vs one joint softmax.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

ACTION_CLASSES = (
    "move_to",
    "grasp",
    "place_back",
    "pour_into",
    "open",
    "pour_away",
    "hold",
    "heat",
    "close",
    "turn_on",
    "clean",
    "put_into",
    "task_fail",
)
OBJECT_CLASSES = (
    "cup",
    "pot",
    "water_dispenser",
    "tea_box",
    "water",
    "bowl",
    "eraser",
    "board",
    "washing_machine",
    "teapot",
    "clothes",
    "closet",
    "task_fail",
)


def _load() -> dict[str, Any]:
    tables = json.loads((Path(__file__).with_name("paper_tables.json")).read_text())
    # rows of numbers as tuples: read-only, as the published tables are
    return {
        name: {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
        if isinstance(table, dict)
        else table
        for name, table in tables.items()
    }


_TABLES = _load()
TABLE_I_ACTIONS: dict[str, tuple[float, ...]] = _TABLES["TABLE_I_ACTIONS"]
TABLE_I_OBJECTS: dict[str, tuple[float, ...]] = _TABLES["TABLE_I_OBJECTS"]
TABLE_II: dict[str, float] = _TABLES["TABLE_II"]
TABLE_III: dict[str, tuple[float, ...]] = _TABLES["TABLE_III"]
TABLE_IV: dict[str, tuple[float, ...]] = _TABLES["TABLE_IV"]
AOG_LSTM_UNSEEN: float = _TABLES["AOG_LSTM_UNSEEN"]
TABLE_V: dict[str, float] = _TABLES["TABLE_V"]
TABLE_VI: dict[str, float] = _TABLES["TABLE_VI"]
TABLE_VII: dict[str, float] = _TABLES["TABLE_VII"]
