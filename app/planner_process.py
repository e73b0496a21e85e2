"""A planner process (`python -m app.planner_process FD`): what app.plan_workers starts.

It holds a `Planner` around the service's models, sent to it as checkpoint bytes, and plans
the chunks of scene rows the service sends, answering with the dicts the service's own pass
gives (`app.plan_answer`). It reads and writes messages on the socket it was given, and
exits when the service closes its end.

A message is its pickle's length, then the pickle: the process is the service's own child,
reading only what the service sends.
"""

from __future__ import annotations

import os
import pickle
import socket
import struct
import sys
from typing import Any

_HEADER = struct.Struct("!Q")

# A scene in a chunk: (task, SceneRows.placed, SceneRows.agent).
Row = tuple[str, tuple, tuple[float, float]]


def frame(message: tuple) -> bytes:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    return _HEADER.pack(len(data)) + data


def read_frame(reader: Any) -> Any:
    """The next message from a binary file (blocking); EOFError when the socket closed."""
    header = reader.read(_HEADER.size)
    if len(header) < _HEADER.size:
        raise EOFError("the socket closed")
    size = frame_size(header)
    data = reader.read(size)
    if len(data) < size:
        raise EOFError("the socket closed")
    return pickle.loads(data)


def frame_size(header: bytes) -> int:
    return _HEADER.unpack(header)[0]


HEADER_SIZE = _HEADER.size


def serve(sock: socket.socket) -> None:
    """The process's whole life: models in, chunks in, answers out, until the service goes
    away (its end of the socket closes)."""
    # The planner loads here, in the process, not where the service imports this module (for
    # its messages): before saying ready, not on the first chunk.
    from app.gc_tuning import paused
    from ml.planner import Planner  # noqa: F401

    with sock, sock.makefile("rb") as reader, sock.makefile("wb") as writer:

        def send(reply: tuple) -> None:
            writer.write(frame(reply))
            writer.flush()

        send(("ok", os.getpid()))
        planner = None
        while True:
            try:
                message = read_frame(reader)
            except (EOFError, OSError):
                return
            try:
                if message[0] == "models":
                    planner = _planner(*message[1:])
                    reply: tuple = ("ok", None)
                else:
                    with paused():  # a chunk's rows and answers: no cycles among them
                        reply = ("ok", _plan(planner, *message[1:]))
            except Exception as exc:  # noqa: BLE001 - reported to the service, which plans it
                reply = ("error", f"{type(exc).__name__}: {exc}")
            try:
                send(reply)
            except OSError:
                return


def _planner(blobs: tuple[bytes | None, bytes | None]) -> Any:
    # In the process only (the service imports this module for its messages).
    from app.gc_tuning import tune_gc
    from ml.checkpoint import load_checkpoint, read_checkpoint
    from ml.domain.domain import Domain
    from ml.planner import Planner

    # One domain for both models, as the service's planner has (the set's first model's).
    domain = Domain.from_dict(read_checkpoint(next(b for b in blobs if b is not None))["domain"])
    action, aog = (None if b is None else load_checkpoint(b, domain) for b in blobs)
    planner = Planner(domain, action_model=action, aog_model=aog)
    tune_gc()  # as the service does once started: what loading made is not collected
    return planner


def _plan(planner: Any, decoder: str, model: dict, rows: list[Row], threads: int) -> list[dict]:
    # In the process only (the service imports this module for its messages).
    import torch

    from app.plan_answer import plan_answers
    from ml.encode.scenes import SceneRows

    if planner is None:
        raise RuntimeError("a chunk came before the models")
    # This process only plans: its thread count stays as the service asks (set per pass, it
    # would be set and restored around every chunk).
    if torch.get_num_threads() != threads:
        torch.set_num_threads(threads)
    vocabulary = planner.domain.vocabulary
    items = [(task, SceneRows(placed, agent, vocabulary)) for task, placed, agent in rows]
    results = planner.plan_batch(items, decoder=decoder, threads=threads)
    return plan_answers(results, decoder, model)


if __name__ == "__main__":
    serve(socket.socket(fileno=int(sys.argv[1])))
