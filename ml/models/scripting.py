"""TorchScript for the small tensor functions that planning calls once per request.

At batch size 1 the cost of such a function is the dispatch of its few dozen operations from
Python, not the arithmetic; TorchScript runs the same operations in the same order from C++
(the same bits) at about a third of the cost per operation. Training keeps the eager function
(autograd, and a traceback a reader can follow).

    logits = planning_version(leaf_logit)(state, ...)   # eager while gradients are on
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable
from typing import Any

import torch


@functools.cache
def scripted(fn: Callable[..., Any]) -> Callable[..., Any]:
    """`fn` as TorchScript, compiled once. TorchScript is deprecated; where scripting fails
    (or it is gone), the function runs as it is."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            return torch.jit.script(fn)
    except Exception:  # noqa: BLE001 - any failure to script leaves the eager function
        return fn


def planning_version(fn: Callable[..., Any]) -> Callable[..., Any]:
    """`fn` itself while gradients are on (training), else its TorchScript."""
    return fn if torch.is_grad_enabled() else scripted(fn)
