"""How a beep probability becomes beeps: the parameters shared by training, evaluation, export
checks and the robot's beep arbiter (docs/experiments.md has the measurements behind them)."""

from __future__ import annotations

# P(beep) at which the robot beeps. Training folds its calibrated threshold into the exported
# model's beep bias, so the exported model's 0.5 means that threshold.
BEEP_THRESHOLD = 0.5
# On the robot, a request that is on stays on until P(beep) falls this far below the threshold,
# so a probability hovering at it does not chatter.
BEEP_HYSTERESIS = 0.1
# How long one beep lasts (the simulated robot's sound; the ERVO push lasts as long).
BEEP_DURATION_S = 0.5
# The robot starts a beep at most this often. Shorter than a beep, so a sustained request beeps
# without gaps, as in training, where the robot beeps during every step the policy asks to.
BEEP_INTERVAL_S = 0.4
