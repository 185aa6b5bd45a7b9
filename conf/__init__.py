# Makes conf/ importable as the package tea.conf inside the wheel (see setup.py); Hydra reads it as pkg://tea.conf.
