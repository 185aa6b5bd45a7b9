# tea-finetune's logging: the console shows the messages as they are (the progress bar is on stderr), and
# finetune.log in the checkpoint folder keeps them with timestamps plus one line per logged training step (DEBUG).
version: 1
formatters:
  plain:
    format: '%(message)s'
  stamped:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: plain
    level: INFO
    stream: ext://sys.stdout
  file:
    class: logging.FileHandler
    formatter: stamped
    level: DEBUG
    filename: ${hydra.runtime.output_dir}/finetune.log
loggers:
  tea.finetune:
    level: DEBUG
root:
  level: INFO
  handlers: [console, file]
disable_existing_loggers: false
