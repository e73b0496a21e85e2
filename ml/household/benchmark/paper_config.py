"""The report's section on the paper's configuration: its targets, how its AOG-LSTM trained
(per epoch and per or-node, on train and val), and its Action-LSTM with a perfect teacher.

`PaperConfigSection(results).markdown()` is what ml.household.benchmark.report puts under
"The paper's configuration"; it reads only what ml.household.benchmark.run recorded.
"""

from __future__ import annotations

from typing import Any

from ml.household.benchmark.tables import pct, table

# Targets of the paper configuration (docs/benchmark.md says where they come from).
PAPER_TARGETS = {"train_or_node": 0.95, "aog_test_sequence": 0.30, "unseen_gain": 0.10}
HISTORY_ROWS = 12  # epochs shown in the per-epoch table (evenly spaced, plus the chosen one)


def cell(text: str) -> str:
    """A markdown table cell: the optional steps' labels O{x | ε} hold a pipe."""
    return text.replace("|", "\\|")


def answer_in_input(label: str) -> bool:
    """Household or-nodes decided by one attribute of one object, a bit of f^I: whether the
    cup holds water (EmptyCup) and the optional steps O{open(tea_box) | ε}, O{heat(pot) | ε},
    ... (a lid, a door, a temperature, a power switch). Reach(X) and the water sources
    compare distances; Task needs presence and states of several objects."""
    return label == "EmptyCup" or label.startswith("O{")


class PaperConfigSection:
    def __init__(self, results: dict[str, Any]) -> None:
        self.r = results
        self.models = results["models"]
        self.aog = results["training"].get("paper/aog_lstm") or {}

    def _seq(self, key: str, split: str, decoder: str) -> float | None:
        m = (self.models.get(key) or {}).get(f"{split}/{decoder}")
        return None if m is None else m["sequence_accuracy"]

    def _decisions(self, key: str, decoder: str) -> dict[str, Any]:
        m = (self.models.get(key) or {}).get(f"test/{decoder}") or {}
        return m.get("decision_errors") or {}

    # -- targets ----------------------------------------------------------------------------

    def targets(self) -> tuple[str, list[str]]:
        rows: list[list[str]] = []
        missed: list[str] = []

        def check(name: str, value: float | None, target: float, shown: str) -> None:
            met = value is not None and value >= target
            rows.append([cell(name), pct(value), shown, "met" if met else "MISSED"])
            if not met:
                missed.append(name)

        train = (self.aog.get("train") or {}).get("or_node_accuracy")
        check(
            "AOG-LSTM or-node accuracy, its training set",
            train,
            PAPER_TARGETS["train_or_node"],
            f"≥ {pct(PAPER_TARGETS['train_or_node'])}",
        )
        aog, mlp = self._decisions("paper/aog_lstm", "aog"), self._decisions("mlp", "greedy")
        for label in sorted(k for k in set(aog) | set(mlp) if answer_in_input(k)):
            ours = aog.get(label, {}).get("accuracy")
            theirs = mlp.get(label, {}).get("accuracy")
            if theirs is None:
                continue
            check(f"AOG-LSTM on test, {label}", ours, theirs, f"≥ MLP {pct(theirs)}")
        check(
            "AOG-LSTM plans right, test",
            self._seq("paper/aog_lstm", "test", "aog"),
            PAPER_TARGETS["aog_test_sequence"],
            f"≥ {pct(PAPER_TARGETS['aog_test_sequence'])}",
        )
        w_aog = self._seq("paper/w_aog", "test_unseen", "greedy")
        wo_aog = self._seq("paper/wo_aog", "test_unseen", "greedy")
        gain = None if w_aog is None or wo_aog is None else w_aog - wo_aog
        check(
            "Action-LSTM w/ AOG minus w/o AOG, test_unseen, greedy (points)",
            gain,
            PAPER_TARGETS["unseen_gain"],
            f"≥ {pct(PAPER_TARGETS['unseen_gain'])}",
        )
        return table(["target (paper config)", "here", "target", ""], rows), missed

    # -- the AOG-LSTM's training ---------------------------------------------------------------

    def history(self) -> str:
        history = [h for h in self.aog.get("history", []) if h.get("member", 0) == 0]
        if not history:
            return "(no training history recorded)"
        chosen = (self.aog.get("selected") or {}).get("selected_epochs", [None])[0]
        step = max(1, len(history) // HISTORY_ROWS)
        shown = [h for h in history if h["epoch"] % step == 0 or h["epoch"] in (1, chosen)]
        rows = [
            [
                f"**{h['epoch']}** (chosen)" if h["epoch"] == chosen else str(h["epoch"]),
                f"{h['loss']:.3f}",
                pct(h.get("train_or_node_accuracy")),
                pct(h.get("val_or_node_accuracy")),
                pct(h.get("val_sequence_accuracy")),
                pct((h.get("train_per_or_node") or {}).get("EmptyCup")),
                pct((h.get("val_per_or_node") or {}).get("EmptyCup")),
            ]
            for h in shown
        ]
        return table(
            [
                "epoch",
                "training loss",
                "train or-node",
                "val or-node",
                "val sequence",
                "train EmptyCup",
                "val EmptyCup",
            ],
            rows,
        )

    def per_or_node(self) -> str:
        """At the chosen epoch: per or-node label, teacher-forced on train and val, and on
        test the decisions reached with every earlier one right, beside the paper MLP's."""
        train = (self.aog.get("train") or {}).get("per_or_node") or {}
        val = self.aog.get("val_per_or_node") or {}
        aog, mlp = self._decisions("paper/aog_lstm", "aog"), self._decisions("mlp", "greedy")
        labels = sorted(set(train) | set(val) | set(aog), key=lambda k: (k.startswith("Reach"), k))
        rows = [
            [
                cell(label),
                "yes" if answer_in_input(label) else "",
                pct(train.get(label)),
                pct(val.get(label)),
                pct(aog.get(label, {}).get("accuracy")),
                pct(mlp.get(label, {}).get("accuracy")),
            ]
            for label in labels
            if label != "(not a parse)"
        ]
        return table(
            [
                "or-node",
                "answer in f^I",
                "train",
                "val",
                "test (AOG-LSTM)",
                "test (MLP, greedy)",
            ],
            rows,
        )

    def teachers(self) -> str:
        """The paper's Action-LSTM taught by nobody, by its AOG-LSTM, and by the oracle."""
        rows = []
        for key, label in (
            ("paper/wo_aog", "w/o AOG (215 annotations)"),
            ("paper/w_aog", "w/ AOG (+ the pool, labelled by the paper AOG-LSTM)"),
            ("paper/oracle_extra", "w/ oracle labels (+ extra_train, tasks 1-12, oracle)"),
        ):
            rows.append(
                [
                    label,
                    *(
                        pct(self._seq(key, split, decoder))
                        for split in ("test", "test_unseen")
                        for decoder in ("greedy", "constrained")
                    ),
                ]
            )
        return table(
            [
                "paper Action-LSTM",
                "test greedy",
                "test constrained",
                "test_unseen greedy",
                "test_unseen constrained",
            ],
            rows,
        )

    def markdown(self) -> str:
        target_table, missed = self.targets()
        stored = self.aog.get("config") or {}
        # a config is stored as its architecture and training parts (flat in older runs)
        cfg = {**stored, **stored.get("architecture", {}), **stored.get("training", {})}
        gen = (self.r.get("generation") or {}).get("paper") or {}
        quantiles = gen.get("uncertainty_quantiles") or {}
        return "\n".join(
            [
                target_table,
                "",
                "All targets met." if not missed else "Missed: " + "; ".join(missed) + ".",
                "",
                f"The paper AOG-LSTM trained with {cfg.get('optimizer', '?')} at lr "
                f"{cfg.get('lr', '?')}, momentum {cfg.get('momentum', '?')}, weight decay "
                f"{cfg.get('weight_decay', '?')}, batch {cfg.get('batch_size', '?')}, "
                f"{cfg.get('epochs', '?')} epochs, eq. 2 per {cfg.get('loss_per', '?')}, "
                f"an L2 penalty of {cfg.get('image_decay', 0)} on W_fI and noise of std "
                f"{cfg.get('image_noise', 0)} on f^I while training "
                f"(ml/models/config.py says why), the epoch chosen on val by "
                f"{cfg.get('select_on', '?')} accuracy. Its pool labels: "
                f"{pct(gen.get('label_accuracy'))}% equal to the oracle's plan; uncertainty "
                + ", ".join(f"{k} {v:.3f}" for k, v in quantiles.items())
                + ".",
                "",
                "Per epoch (teacher-forced or-node accuracy on the 215 annotations and on val; "
                "val's greedy parse every few epochs):",
                "",
                self.history(),
                "",
                "Per or-node at the chosen epoch:",
                "",
                self.per_or_node(),
                "",
                "The paper's Action-LSTM with no teacher, its AOG-LSTM, and a perfect one:",
                "",
                self.teachers(),
            ]
        )
