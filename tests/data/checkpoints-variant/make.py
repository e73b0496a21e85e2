"""Write checkpoints as the code before the model registry did (config.variant), and the
plans they gave, for tests/test_checkpoint_compat.py. Run in a checkout of that code:
    python tests/data/checkpoints-variant/make.py OUT_DIR
"""

import json
import sys
from pathlib import Path

import torch
from ml.plan_encoding import model_spec

from ml.checkpoint import save_checkpoint
from ml.household import load_household
from ml.household.dataset import build_samples
from ml.models.action_lstm import ActionLSTMConfig
from ml.models.aog_lstm import AOGLSTMConfig, build_aog_lstm
from ml.planner import Planner
from ml.train import build_model

out = Path(sys.argv[1])
out.mkdir(parents=True, exist_ok=True)
domain = load_household()
rows = build_samples(0, splits=("val",))["val"][:8]
items = [(r.task, r.scene) for r in rows]
expected = {"items": [r.id for r in rows] if hasattr(rows[0], "id") else None, "plans": {}}
small = dict(hidden=16, feature_hidden=16)
for variant in ("paper", "ours"):
    extra = dict(object_hidden=8, embed_dim=8, scorer_hidden=8) if variant == "ours" else {}
    torch.manual_seed(0)
    action = build_model(
        "action_lstm",
        ActionLSTMConfig(variant=variant, **small, **extra),
        model_spec(domain),
        domain,
    ).eval()
    aog = build_aog_lstm(AOGLSTMConfig(variant=variant, **small), domain, seed=0).eval()
    for kind, model, decoders in (
        ("action_lstm", action, ("constrained", "greedy")),
        ("aog_lstm", aog, ("aog",)),
    ):
        name = f"{kind}-{variant}"
        save_checkpoint(out / f"{name}.pt", model, domain=domain, step=1, metrics={})
        planner = Planner.for_model(domain, model)
        for decoder in decoders:
            results = planner.plan_batch(items, decoder=decoder)
            expected["plans"][f"{name}/{decoder}"] = [
                [[str(a), round(p, 6)] for a, p in r.steps] for r in results
            ]
(out / "expected.json").write_text(json.dumps(expected, indent=1) + "\n")
print("ok")
