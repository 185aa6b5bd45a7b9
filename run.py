"""python run.py [overrides]  — e.g.  python run.py segmenter=sam2 vlm=qwen  or  python run.py experiment=agrivln"""

import hydra
from omegaconf import DictConfig

from tea.core.secrets import install

install()  # before Hydra parses the command line: keys in overrides never reach a log, the console or a folder name


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig) -> float:
    from tea.runtime.app import main as run_main

    return run_main(cfg)


if __name__ == "__main__":
    from pathlib import Path

    from tea.runtime.config import run_hydra

    run_hydra(main, str(Path(__file__).resolve().parent / "conf"))  # Hydra's composition errors: one line, exit 2
