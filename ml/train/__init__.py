"""Training, one module per model family, on a common loop.

- `aog_lstm`: `train_aog_lstm` (eq. 2) and `aog_metrics`;
- `action_lstm`: `train_action_lstm` (eq. 6-7, with the curriculum) for the Action-LSTM and
  the sequence baselines;
- `loop`: callbacks, cancellation, the optimiser, the result type; `curriculum`: eq. 6's
  schedule; `context`: the thread count and eval mode a block of torch work runs in.
"""
