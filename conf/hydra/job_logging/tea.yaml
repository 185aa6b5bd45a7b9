# Hydra's default job logging minus its file handler: Hydra would create results/<name>/run.log before the
# run's config is even validated. tea.runtime.run_folder adds run.log itself once the run folder is locked.
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stdout
root:
  level: INFO
  handlers: [console]
disable_existing_loggers: false
