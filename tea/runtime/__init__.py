"""The run's machinery, none of which changes a result: the thin runner (``runner``), the run folder
(``run_folder``), writer threads (``writers``), the hook protocol and the objects callbacks receive (``context``),
signals (``signals``), console output (``console``), worker processes (``workers``) and the Hydra app (``app``).
Nothing here imports ``tea.report``; callbacks (``tea.callbacks``) sit above this package and may."""
