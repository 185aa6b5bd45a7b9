"""``python -m tea.report SUBCOMMAND ...``: the same as ``tea-report`` (tea.report.cli)."""

from tea.report.cli import main

raise SystemExit(main())
