"""`decoder: "auto"`: which of the active models answers a plan request, and why.

The two trained models can both plan: the Action-LSTM (decoded through the task's AOG,
`constrained`) and the AOG-LSTM (its parse, `aog`). Robots should get the better one, so
`auto` (the default of POST /plan) serves the decoder whose model has the higher sequence
accuracy on val; a tie, or a missing number, goes to the Action-LSTM (the paper's planner).
Where only one model is active, it answers.

The val number of a version is what the evaluate job stored under `metrics["val"]`
(`sequence_accuracy`: the whole plan right, ml.metrics.evaluate); before that job ran, the
training job's own val selection score (`val_sequence_accuracy` of the Action-LSTM,
`sequence_accuracy` of the AOG-LSTM's parses).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

KIND_DECODER = {"action_lstm": "constrained", "aog_lstm": "aog"}
KIND_NAME = {"action_lstm": "Action-LSTM", "aog_lstm": "AOG-LSTM"}


def val_accuracy(metrics: dict[str, Any] | None) -> float | None:
    """A version's sequence accuracy on val, from its stored metrics; None if unknown."""
    val = (metrics or {}).get("val") or {}
    for key in ("sequence_accuracy", "val_sequence_accuracy"):
        value = val.get(key)
        if isinstance(value, int | float):
            return float(value)
    return None


@dataclass(frozen=True)
class DecoderChoice:
    decoder: str | None  # None: no model is active
    reason: str
    val: dict[str, float | None]  # kind -> val sequence accuracy

    def to_dict(self) -> dict[str, Any]:
        return {"decoder": self.decoder, "reason": self.reason, "val": self.val}


def _pct(value: float | None) -> str:
    return "unknown" if value is None else f"{100 * value:.1f}%"


def choose_decoder(
    action_metrics: dict[str, Any] | None, aog_metrics: dict[str, Any] | None
) -> DecoderChoice:
    """The decoder `auto` serves, given each kind's active-version metrics (None: no active
    version of that kind)."""
    action = val_accuracy(action_metrics) if action_metrics is not None else None
    aog = val_accuracy(aog_metrics) if aog_metrics is not None else None
    val = {"action_lstm": action, "aog_lstm": aog}
    if action_metrics is None and aog_metrics is None:
        return DecoderChoice(None, "no model is active: run the pipeline", val)
    if aog_metrics is None:
        return DecoderChoice("constrained", "only the Action-LSTM is trained", val)
    if action_metrics is None:
        return DecoderChoice("aog", "only the AOG-LSTM is trained", val)
    if action is None or aog is None:
        return DecoderChoice(
            "constrained",
            f"val accuracy not recorded for both (Action-LSTM {_pct(action)}, AOG-LSTM "
            f"{_pct(aog)}): the Action-LSTM answers until the evaluate job has run",
            val,
        )
    if aog > action:
        return DecoderChoice(
            "aog",
            f"the AOG-LSTM's parse is better on val ({_pct(aog)} vs the Action-LSTM's "
            f"{_pct(action)})",
            val,
        )
    same = "as good as" if aog == action else "better than"
    return DecoderChoice(
        "constrained",
        f"the Action-LSTM is {same} the AOG-LSTM's parse on val ({_pct(action)} vs "
        f"{_pct(aog)}; ties go to the Action-LSTM)",
        val,
    )
