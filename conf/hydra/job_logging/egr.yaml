# Hydra's default job logging less its file handler: egr-train adds the same file,
# <run dir>/<job name>.log, itself once every check of the run has passed, so that a refused run
# writes nothing into a directory (egr_gp/training/cli.py).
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
