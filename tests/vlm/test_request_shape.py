"""What the GPT-4.1 configs send, against the released code (vlm.py / llm.py): image bytes, detail, sampling."""

import base64
import json

import cv2
import numpy as np
from omegaconf import OmegaConf

from tea.core.types import Frame
from tea.vlm.base import GenerationConfig, Message
from tea.vlm.openai_backend import OpenAIChatModel

from tests.conftest import CONF_DIR


def _model(name: str, group: str = "vlm") -> OpenAIChatModel:
    node = OmegaConf.load(CONF_DIR / group / f"{name}.yaml")
    kw = {k: v for k, v in OmegaConf.to_container(node).items() if k != "_target_"}
    kw.update(base_url="http://127.0.0.1:9/v1", api_key_env=None)
    return OpenAIChatModel(**kw)


def _body(model, messages):
    raw = model.request_body(messages, GenerationConfig(temperature=1e-4, max_tokens=1024))
    return json.loads(raw)


def test_decider_config_sends_the_jpeg_file_with_detail_high_and_temperature_only(tmp_path):
    img = np.random.default_rng(0).integers(0, 255, (36, 64, 3), dtype=np.uint8)
    p = tmp_path / "frame_0'0.jpg"
    cv2.imwrite(str(p), img)
    frame, drawn = Frame.from_file(p), Frame.from_array(img)
    body = _body(_model("gpt41mini"), [Message.text("system", "s"), Message("user", ["text", frame, drawn])])
    assert body["temperature"] == 1e-4 and "max_tokens" not in body and "max_completion_tokens" not in body
    parts = body["messages"][1]["content"]
    assert [p["type"] for p in parts] == ["text", "image_url", "image_url"]
    url = parts[1]["image_url"]["url"]
    assert url.startswith("data:image/jpeg;base64,") and base64.b64decode(url.split(",", 1)[1]) == p.read_bytes()
    assert parts[2]["image_url"]["url"].startswith("data:image/png;base64,")  # drawn images: lossless
    assert all(q["image_url"]["detail"] == "high" for q in parts[1:])


def test_planner_config_sends_no_sampling_fields():
    body = _body(_model("gpt41", "llm"), [Message.text("system", "s"), Message.text("user", "u")])
    assert set(body) == {"model", "messages"} and body["model"] == "gpt-4.1"


def test_default_backend_still_sends_both():
    m = OpenAIChatModel("m", base_url="http://127.0.0.1:9/v1", api_key_env=None)
    body = _body(m, [Message.text("user", "u")])
    assert body["temperature"] == 1e-4 and body["max_tokens"] == 1024
