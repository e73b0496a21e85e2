"""The Action-LSTM (eq. 5): config validation, shapes, masking, teacher forcing = stepping."""

from __future__ import annotations

import pytest
import torch
from action_helpers import domain, splits, tiny_config

from ml.decode import compile_domain
from ml.encode.plans import IGNORE, encode_features, encode_plans, model_spec
from ml.encode.scenes import SceneEncoder
from ml.models import build_model
from ml.models.action_lstm_ours import ActionLSTMOurs
from ml.models.config import ActionLSTMConfig, AOGLSTMConfig
from ml.train.action_lstm import EncodedSet


def _batch(n: int = 6):  # type: ignore[no-untyped-def]
    d = domain()
    samples = splits()["train"][:n]
    spec = model_spec(d)
    data = EncodedSet(d, spec, samples)
    return d, spec, data, data.batch(torch.arange(n))


def test_config_rejects_bad_values_by_name() -> None:
    with pytest.raises(ValueError, match="optimizer='big': allowed: sgd, adam"):
        ActionLSTMConfig(optimizer="big")
    with pytest.raises(ValueError, match=r"ActionLSTMArchitecture.hidden=0: must be >= 1"):
        ActionLSTMConfig(hidden=0)
    # both parts' problems in one message
    with pytest.raises(ValueError, match=r"hidden=0: .*; ActionLSTMTraining.epochs=0"):
        ActionLSTMConfig(hidden=0, epochs=0)
    with pytest.raises(ValueError, match="unknown fields colour"):
        ActionLSTMConfig.from_dict({"colour": "red"})
    config = ActionLSTMConfig(hidden=64)
    assert ActionLSTMConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="ActionLSTMTraining: unknown fields hidden"):
        ActionLSTMConfig.from_dict({"training": {"hidden": 8}})  # a field in the wrong part


def test_a_config_is_an_architecture_and_a_training() -> None:
    config = ActionLSTMConfig(hidden=48, epochs=7)
    assert config.to_dict().keys() == {"architecture", "training"}
    assert config.architecture.hidden == 48 and config.training.epochs == 7
    # flat fields (a job's parameters, files written before the split) still build it
    flat = {**config.to_dict()["architecture"], **config.to_dict()["training"]}
    assert ActionLSTMConfig.from_dict(flat) == config
    # the same architecture trained another way compares equal as an architecture
    longer = config.replace(epochs=70)
    assert longer.architecture == config.architecture and longer != config
    with pytest.raises(ValueError, match="expected ActionLSTMArchitecture, got AOGLSTMArch"):
        ActionLSTMConfig(architecture=AOGLSTMConfig().architecture)


def test_paper_config_and_our_defaults() -> None:
    config = ActionLSTMConfig.paper()
    assert (
        config.architecture.hidden,
        config.architecture.feature_hidden,
        config.training.batch_size,
    ) == (512, 256, 40)
    assert (
        config.training.optimizer,
        config.training.lr,
        config.training.momentum,
        config.training.weight_decay,
    ) == (
        "sgd",
        0.1,
        0.9,
        5e-4,
    )
    assert (config.training.tau_start, config.training.tau_step, config.training.curriculum_k) == (
        0.2,
        0.2,
        100,
    )
    assert ActionLSTMConfig.paper(epochs=7).training.epochs == 7
    ours = ActionLSTMConfig().training
    assert (ours.optimizer, ours.select_decoder) == ("adam", "constrained")


@pytest.mark.parametrize("kind", ["action_lstm", "action_lstm_ours"])
def test_shapes(kind: str) -> None:
    d, spec, data, (inputs, targets) = _batch()
    model = build_model(kind, tiny_config(), d, spec=spec)
    logits, loss = model(inputs, targets)
    batch, steps = inputs["prev_action"].shape
    assert logits[0].shape == (batch, steps, spec.n_actions + 1)  # + stop
    assert logits[1].shape == (batch, steps, spec.n_objects + 1)
    if kind == "action_lstm_ours":  # one score per AOG atomic action, + stop
        assert logits[2].shape == (batch, steps, len(spec.atomic_actions) + 1)
    assert loss.ndim == 0 and torch.isfinite(loss)
    state = model.begin({k: v for k, v in inputs.items() if k in data.features})
    scores, _ = model.step(state, inputs["prev_action"][:, 0], inputs["prev_object"][:, 0])
    assert scores.shape == (batch, spec.n_actions * spec.n_objects + 1)


@pytest.mark.parametrize("kind", ["action_lstm", "action_lstm_ours"])
def test_teacher_forcing_equals_stepping(kind: str) -> None:
    """forward() over a whole plan and step() one token at a time compute the same model."""
    d, spec, data, (inputs, targets) = _batch()
    torch.manual_seed(0)
    model = build_model(kind, tiny_config(), d, spec=spec).eval()
    logits, _ = model(inputs, targets)
    features = {k: v for k, v in inputs.items() if k in data.features}
    state = model.begin(features)
    # The decoder follows the automaton along the plan; so does this test.
    _, automaton = compile_domain(d)
    states = automaton.root_states(data.tasks)
    for t in range(inputs["prev_action"].shape[1]):
        rows = states.clamp(min=0)
        graph = {
            "context_object": automaton.context_object[rows],
            "allowed": automaton.allowed[rows] | (states < 0)[:, None],
        }
        scores, state = model.step(
            state, inputs["prev_action"][:, t], inputs["prev_object"][:, t], graph
        )
        ids = data.target_ids[:, t].clamp(max=automaton.next_state.shape[1] - 1)
        states = torch.where(states >= 0, automaton.next_state[states.clamp(min=0), ids], states)
        if kind == "action_lstm":
            from ml.models.action_lstm import factored_scores

            expected = factored_scores(logits[0][:, t], logits[1][:, t])
            assert torch.allclose(scores, expected, atol=1e-5)
        else:
            cols = model.candidates.cand_table
            expected = torch.log_softmax(logits[2][:, t], dim=-1)
            assert torch.allclose(scores[:, cols], expected, atol=1e-5)


def test_padding_does_not_change_the_loss() -> None:
    d, spec, data, (inputs, targets) = _batch()
    model = ActionLSTMOurs(tiny_config(), spec, d).eval()
    _, loss = model(inputs, targets)
    # Scribble over the inputs after each plan's end: the masked loss must not move.
    scribbled = dict(inputs)
    pad = targets["action"] == IGNORE
    scribbled["prev_action"] = torch.where(pad, 3, inputs["prev_action"])
    scribbled["prev_object"] = torch.where(pad, 2, inputs["prev_object"])
    _, again = model(scribbled, targets)
    assert torch.allclose(loss, again)


def test_encode_plans_layout() -> None:
    d = domain()
    spec = model_spec(d)
    plan = splits()["train"][0].plan
    seq = encode_plans(spec, [plan, plan[:2]])
    k = len(plan)
    assert seq["prev_action"][0, 0] == spec.n_actions  # the start token
    assert seq["action"][0, k] == spec.n_actions  # stop after the last step
    assert seq["lengths"].tolist() == [k + 1, 3]
    assert (seq["action"][1, 3:] == IGNORE).all()


def test_ours_features_carry_the_relations() -> None:
    d = domain()
    sample = splits()["train"][0]
    features = encode_features(d, SceneEncoder(d.vocabulary), [sample.task], [sample.scene])
    spec = model_spec(d)
    assert features["objects"].shape == (1, spec.n_slots, spec.object_dim)
    assert features["object_mask"][0, -1]  # the agent token is always there
    cup = d.vocabulary.object_tokens.index("cup")
    obj = sample.scene.get("cup")
    if obj is not None:
        ax, ay = sample.scene.agent
        cx, cy = obj.center
        expected = ((ax - cx) ** 2 + (ay - cy) ** 2) ** 0.5
        assert features["distances"][0, cup, -1].item() == pytest.approx(expected, abs=1e-5)
    with pytest.raises(ValueError, match="unknown task 'nope'"):
        encode_features(d, SceneEncoder(d.vocabulary), ["nope"], [sample.scene])


@pytest.mark.parametrize("kind", ["action_lstm", "action_lstm_ours"])
def test_every_parameter_learns_from_the_loss(kind: str) -> None:
    """A module the loss never reaches (say, a feature wired to nothing) is a silent bug."""
    d, spec, data, (inputs, targets) = _batch(12)
    model = build_model(kind, tiny_config(), d, spec=spec)
    _, loss = model(inputs, targets)
    loss.backward()
    assert [n for n, p in model.named_parameters() if p.grad is None] == []


def test_feasibility_speaks_against_task_fail_only() -> None:
    d, spec, data, (inputs, targets) = _batch(4)
    model = ActionLSTMOurs(tiny_config(), spec, d).eval()
    logits, _ = model(inputs, targets)
    with torch.no_grad():
        model.fail_weight[1] += 5.0  # the bias against task_fail
    shifted, _ = model(inputs, targets)
    moved = (shifted[2] - logits[2]).abs().amax(dim=(0, 1)) > 1e-4  # per candidate
    assert moved.tolist() == model.fail_candidate.tolist()


class _Recorder:
    def __init__(self, stop_after: int) -> None:
        self.epochs: list[tuple[int, int]] = []
        self.stop_after = stop_after

    def on_epoch(self, epoch: int, total: int, loss: float, metrics: dict) -> None:
        assert loss > 0 and "n_samples" in metrics
        self.epochs.append((epoch, total))

    def should_stop(self) -> bool:
        return len(self.epochs) >= self.stop_after


def test_callbacks_report_progress_and_cancel() -> None:
    from ml.train.action_lstm import train_action_lstm
    from ml.train.loop import TrainingCancelled

    data = splits()
    recorder = _Recorder(stop_after=2)
    with pytest.raises(TrainingCancelled) as err:
        train_action_lstm(
            domain(),
            data["train"][:30],
            [],
            data["val"][:5],
            tiny_config(epochs=5),
            seed=0,
            callbacks=recorder,
            kind="action_lstm",
        )
    assert recorder.epochs == [(0, 5), (1, 5)]
    assert err.value.epoch == 2


def test_a_share_of_the_loss_is_over_every_candidate() -> None:
    """Greedy decoding reads the candidates' whole distribution, which the grammar-normalised
    loss never pushes down outside the grammar: `free_loss` adds that share, exactly."""
    d, spec, data, (inputs, targets) = _batch()
    with pytest.raises(ValueError, match="free_loss=-0.5: must be >= 0"):
        tiny_config().replace(free_loss=-0.5)
    losses = {}
    for share in (0.0, 0.25):
        torch.manual_seed(0)
        model = build_model(
            "action_lstm_ours", tiny_config().replace(free_loss=share), d, spec=spec
        )
        model.eval()  # no dropout: the same logits both times
        logits, losses[share] = model(inputs, targets)
    free = torch.nn.functional.cross_entropy(
        logits[2].flatten(0, 1), targets["atomic"].flatten(), ignore_index=IGNORE
    )
    assert free > 0
    assert torch.allclose(losses[0.25] - losses[0.0], 0.25 * free)
