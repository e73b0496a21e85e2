"""Encoding, a step of its own: scenes, AOG graphs, parse states and plans as tensors.

- `scenes`: f^I, object rows and distances (`SceneEncoder`), f^T (`task_one_hot`);
- `scene_json`: a scene as a client sent it straight to the encoder's rows (`SceneReader`);
- `aog`: the paper's AOG encoding of a (pruned) graph (`AOGEncoder`);
- `graphs`: every task's AOG structure as tables (`GraphTables`);
- `parse_states`: the (task, choice prefix) states the AOG-LSTM steps through;
- `plans`: atomic-action ids (`AtomicIndex`), a sequence model's spec and its inputs/targets.
"""
