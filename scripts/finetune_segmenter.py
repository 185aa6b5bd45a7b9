"""Fine-tune the segmenter (SAM 2.1, or fit the superpixel fallback) on GT instance masks: docs/finetuning.md.

    python scripts/finetune_segmenter.py preset=smoke name=smoke          # tiny random SAM 2, CPU, < 3 min
    python scripts/finetune_segmenter.py model.path=facebook/sam2.1-hiera-large name=sam2l-sparse
    python scripts/finetune_segmenter.py model=superpixel name=superpixel_sparse
    python scripts/finetune_segmenter.py eval_only=true model.path=checkpoints/smoke
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import hydra  # noqa: E402

# the app's own groups (data, model, trainer, preset) live in conf/finetune/, out of run.py's composition
sys.argv[1:1] = ["--config-dir", str(ROOT / "conf" / "finetune")]


@hydra.main(version_base=None, config_path="../conf", config_name="finetune")
def main(cfg):
    from tea.finetune.app import hydra_main

    return hydra_main(cfg)


if __name__ == "__main__":
    main()
