# Hydra's own log lines, plain, without the sweep plugins' setup noise (tea.experiments.sweep.PluginNoiseFilter: the
# launchers' per-batch lines, the Optuna sweeper's study settings, alembic's "setup plugin"); warnings always pass.
version: 1
formatters:
  simple:
    format: '%(message)s'
filters:
  quiet_plugins:
    (): tea.experiments.sweep.PluginNoiseFilter
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    filters: [quiet_plugins]
    stream: ext://sys.stdout
root:
  level: INFO
  handlers: [console]
disable_existing_loggers: false
