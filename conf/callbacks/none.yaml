# callbacks=none: no progress bar, evidence, GT metrics, tracker or figures
