"""`gpgpu tune`: a search over a variant's launch axes whose every evaluated point is a cell of a
normal run. One concern per module: budget (what --budget means), space (the points and their
restrictions), search (optuna's samplers asking, an evaluator answering), session (evaluations as
stored, resumable cells), cache (a tuned shape per device, code and problem; `--set AXIS=tuned`).
The tie set lives in gpgpu/commands/tune.py: it is gpgpu compare's test (the readout layer)."""
