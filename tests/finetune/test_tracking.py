"""The generic tracker methods fine-tuning uses (tea/callbacks/trackers.py): numeric metrics at a step, images as RGB."""

import numpy as np

from tea.callbacks.trackers import NullTracker, WandbTracker


class FakeRun:
    def __init__(self):
        self.logged = []

    def log(self, row, step=None):
        self.logged.append((step, row))


def test_null_tracker_accepts_metrics_and_images():
    t = NullTracker()
    t.log_metrics({"train/loss": 1.0}, step=3)
    t.log_images({"examples/a": np.zeros((4, 4, 3), np.uint8)})


def test_wandb_log_metrics_keeps_numbers_only():
    t = WandbTracker(mode="disabled")
    t.log_metrics({"x": 1.0})  # not started: nothing happens, no error
    t.run = FakeRun()
    t.log_metrics({"train/loss": 0.5, "train/lr": 1e-4, "name": "skip", "flag": True, "none": None}, step=7)
    t.log_metrics({"after/miou": 0.3})
    assert t.run.logged == [(7, {"train/loss": 0.5, "train/lr": 1e-4}), (None, {"after/miou": 0.3})]
