"""``python -m tea.finetune [overrides]``: the same app as the console script ``tea-finetune``."""

from tea.finetune.app import cli

if __name__ == "__main__":
    cli()
