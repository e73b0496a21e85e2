"""The review queue's committee: AOG-LSTMs that parse the generated samples a second time.

Each member is the served kind trained on *all* the annotations, from another seed, and
selected on val like the served one. Where the annotations decide a choice, members agree
with each other and with the teacher; where they leave it open, members guess, and differ.
So a member's other parse points at a label the annotations do not support. (Household
benchmark, seeds 0-2, with 5, 2 and 2 members from other seeds: they disputed 26, 6 and 3 of
2,600 labels, of which 21, 3 and 2 were wrong. Members trained on bootstrap resamples, on an
earlier teacher, disputed 192, of which 19 were wrong: each misses a third of the
annotations and differs from the teacher mostly where *it* lacks one.)

    parses = committee_parses(domain, annotated, val, config, samples, size=2, seed=0)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from ml.domain.domain import Domain
from ml.generate import generate_samples
from ml.models.config import AOGLSTMConfig
from ml.samples import AnnotatedSample, GeneratedSample, PoolItem
from ml.train.aog_lstm import train_aog_lstm

# Member k trains with seed + MEMBER_SEED + k: never the served model's own seed.
MEMBER_SEED = 101


def committee_parses(
    domain: Domain,
    annotated: Sequence[AnnotatedSample],
    val: Sequence[AnnotatedSample],
    config: AOGLSTMConfig,
    samples: Sequence[GeneratedSample],
    size: int,
    seed: int = 0,
    on_member: Callable[[int], None] | None = None,
) -> list[list[tuple[int, ...]]]:
    """Per member, its parse (choices) of each sample, in the samples' order. `on_member(k)`
    runs before member k trains (progress, cancellation)."""
    items = [PoolItem(g.task, g.scene, str(i)) for i, g in enumerate(samples)]
    parses = []
    for k in range(size):
        if on_member is not None:
            on_member(k)
        member = train_aog_lstm(domain, annotated, val, config, seed=seed + MEMBER_SEED + k).model
        by_item = {int(g.sample_id): g.choices for g in generate_samples(member, domain, items)}
        parses.append([tuple(by_item[i]) for i in range(len(items))])
    return parses
