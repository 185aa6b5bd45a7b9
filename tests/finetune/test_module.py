"""Fine-tune the tiny random SAM 2 for a few CPU steps: the loss on a fixed batch falls, the checkpoint saves, and
the sam2 segmenter built from run.py's own config loads it and returns masks on a 640x360 frame (LoRA too)."""

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")
pytest.importorskip("accelerate")

from tea.finetune.data import Sample  # noqa: E402
from tea.finetune.module import Sam2FinetuneModule  # noqa: E402
from tea.finetune.trainer import Trainer, resolve_precision  # noqa: E402
from tea.segment.sam2 import load_sam2  # noqa: E402

CONF = Path(__file__).resolve().parents[2] / "conf"


def one_object_sample(h=360, w=640) -> Sample:
    img = np.full((h, w, 3), (60, 120, 90), np.uint8)
    m = np.zeros((1, h, w), bool)
    m[0, 100:260, 200:420] = True
    img[m[0]] = (30, 30, 215)
    return Sample(img, m, ["bench"], "garden_1", "frame_0'0.jpg")


class Recorder:
    """A tracker that keeps what it is sent (the public NullTracker methods)."""

    def __init__(self):
        self.rows = []

    def log_metrics(self, metrics, step=None):
        self.rows.append((step, dict(metrics)))


def fixed_batch_loss(module, item) -> float:
    module.net.eval()
    with torch.no_grad():
        return float(module.training_step(item, np.random.default_rng(123))["loss"])


def run_segmenter_from_run_config(folder: Path):
    """The segmenter exactly as `python run.py segmenter=sam2 segmenter.model=<folder>` builds it."""
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["name=t", "out_dir=/tmp/unused", "segmenter=sam2",
                                                       f"segmenter.model={folder}", "segmenter.device=cpu",
                                                       "segmenter.points_per_side=4", "segmenter.pred_iou_thresh=0",
                                                       "segmenter.stability_score_thresh=0"])
    return instantiate(cfg.segmenter)


@pytest.mark.slow
def test_overfit_save_and_load_through_run_config(tiny_sam2, tmp_path):
    from tests.segment import field_frame

    module = Sam2FinetuneModule(load_sam2(str(tiny_sam2), None, "cpu", "float32"), prompts=dict(per_image=4),
                                augment=None)
    trainer = Trainer(max_steps=25, batch_size=1, lr=3e-3, device="cpu", schedule="constant", log_every=5)
    trainer.setup(module)
    items = module.build_items([one_object_sample()])
    assert len(items) == 1 and items[0].embeddings is not None  # frozen encoder: cached once
    before = fixed_batch_loss(module, items[0])
    enc_before = {k: v.clone() for k, v in module.net.vision_encoder.state_dict().items()}
    calls = {"n": 0}
    orig = module.net.get_image_embeddings
    module.net.get_image_embeddings = lambda *a, **k: calls.__setitem__("n", calls["n"] + 1) or orig(*a, **k)
    rec = Recorder()
    hist = trainer.fit(module, items, tracker=rec, log_path=tmp_path / "log.jsonl")
    del module.net.get_image_embeddings
    assert calls["n"] == 0  # no encoder call while training: the cache serves every step
    after = fixed_batch_loss(module, items[0])
    assert after < 0.8 * before, (before, after)
    assert [r["step"] for r in hist] == [1, 5, 10, 15, 20, 25] and (tmp_path / "log.jsonl").read_text().count("\n") == 6
    assert all(torch.equal(v, module.net.vision_encoder.state_dict()[k]) for k, v in enc_before.items())
    assert [step for step, _ in rec.rows] == [1, 5, 10, 15, 20, 25]
    assert {"train/loss", "train/lr", "train/dice", "train/images_per_s"} <= set(rec.rows[-1][1])

    out = module.save(tmp_path / "checkpoints" / "ft")
    assert (out / "config.json").is_file() and (out / "model.safetensors").is_file()
    seg = run_segmenter_from_run_config(out)
    segs = seg.segment(field_frame(360, 640))
    assert segs and segs[0].mask.shape == (360, 640)
    # the trained decoder is what the segmenter runs
    saved = seg.loaded.model.mask_decoder.state_dict()
    assert all(torch.allclose(v, saved[k]) for k, v in module.net.mask_decoder.state_dict().items())


@pytest.mark.slow
def test_lora_run_saves_merged_and_loads(tiny_sam2, tmp_path):
    from tests.segment import field_frame

    module = Sam2FinetuneModule(load_sam2(str(tiny_sam2), None, "cpu", "float32"), lora=dict(r=2, alpha=4),
                                prompts=dict(per_image=2), augment=dict(scale=[0.9, 1.1]))
    assert not module.uses_cache
    lora_params = [n for n, p in module.net.named_parameters() if p.requires_grad and "lora_" in n]
    assert lora_params and all("vision_encoder" in n for n in lora_params)
    frozen = [n for n, p in module.net.named_parameters() if "vision_encoder" in n and "lora_" not in n and p.requires_grad]
    assert frozen == []
    trainer = Trainer(max_steps=3, batch_size=1, lr=1e-2, device="cpu")
    trainer.setup(module)
    items = module.build_items([one_object_sample()])
    assert items[0].embeddings is None  # the encoder is in the loop
    trainer.fit(module, items)
    out = module.save(tmp_path / "lora")
    from safetensors.torch import load_file

    keys = load_file(out / "model.safetensors").keys()
    assert not [k for k in keys if "lora" in k]  # merged: a plain transformers checkpoint
    base = load_file(tiny_sam2 / "model.safetensors")
    merged = load_file(out / "model.safetensors")
    qkv = [k for k in merged if k.endswith("attn.qkv.weight")]
    assert qkv and any(not torch.allclose(merged[k], base[k]) for k in qkv)  # the adapters changed the encoder
    segs = run_segmenter_from_run_config(out).segment(field_frame(360, 640))
    assert segs and segs[0].mask.shape == (360, 640)


def test_trainer_settings():
    assert resolve_precision("auto", "cpu") == "no" and resolve_precision("auto", "cuda:0") == "bf16"
    assert resolve_precision("fp32", "cuda") == "no"
    with pytest.raises(ValueError):
        resolve_precision("int8", "cpu")
    t = Trainer(epochs=3, batch_size=2, grad_accum=2, device="cpu")
    assert t.total_steps(10) == 3 * 3 and Trainer(max_steps=7, device="cpu").total_steps(10) == 7


def test_bad_train_module_is_clear(tiny_sam2):
    with pytest.raises(ValueError, match="not a part of Sam2Model"):
        Sam2FinetuneModule(load_sam2(str(tiny_sam2), None, "cpu", "float32"), train_modules=["decoder"])


def test_segment_cache_key_follows_retrained_weights(tmp_path):
    import os

    from tea.segment.sam2 import Sam2Segmenter

    d = tmp_path / "ft"
    d.mkdir()
    (d / "config.json").write_text("{}")
    (d / "model.safetensors").write_bytes(b"old")
    k1 = Sam2Segmenter(model=str(d), device="cpu").config_key()
    (d / "model.safetensors").write_bytes(b"newer")  # retrained into the same folder
    os.utime(d / "model.safetensors", ns=(1, 2))
    assert Sam2Segmenter(model=str(d), device="cpu").config_key() != k1
    # hub ids keep their key (existing caches stay valid)
    assert "weights" not in Sam2Segmenter(model="facebook/sam2.1-hiera-large", device="cpu").config_key()
