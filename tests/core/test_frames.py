"""Frame bytes (issue 22): the size limit read from the header (a huge frame is a named data error, never decoded),
the header parser against real encoders, whole-name matching of folders and frames, episode ids on load errors."""

from __future__ import annotations

import io
import json
import struct

import cv2
import numpy as np
import pytest

from tea.core import frames as F
from tea.data.a2a import EpisodeError, list_frames, load_dataset, parse_episode_dir_name
from tea.data.validate import validate_episode
from tea.runtime.shard import error_episode
from tea.core.types import Frame


def _jpeg(w, h, **params) -> bytes:
    flags = [cv2.IMWRITE_JPEG_PROGRESSIVE, 1] if params.get("progressive") else []
    ok, buf = cv2.imencode(".jpg", np.zeros((h, w, 3), np.uint8), flags)
    assert ok
    return buf.tobytes()


def _claiming(data: bytes, w: int, h: int) -> bytes:
    """A small JPEG whose frame header claims ``w`` x ``h``: what a 10,000 x 10,000 frame looks like to the header
    parser, without writing 100 MP in a test."""
    b = bytearray(data)
    i = 2
    while True:
        assert b[i] == 0xFF
        marker, (length,) = b[i + 1], struct.unpack_from(">H", b, i + 2)
        if marker in (0xC0, 0xC2):
            struct.pack_into(">HH", b, i + 5, h, w)
            return bytes(b)
        i += 2 + length


@pytest.fixture
def limit():
    yield F.set_max_frame_pixels
    F.set_max_frame_pixels(None)


@pytest.mark.parametrize("w,h", [(640, 360), (1, 1), (4000, 3000), (333, 777)])
@pytest.mark.parametrize("progressive", [False, True])
def test_jpeg_size_reads_what_the_encoder_wrote(w, h, progressive):
    assert F.jpeg_size(_jpeg(w, h, progressive=progressive)) == (w, h)


def test_jpeg_size_past_app_segments():
    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (321, 123)).save(buf, "JPEG", exif=b"Exif\x00\x00" + b"\x00" * 5000, comment=b"x" * 300)
    assert F.jpeg_size(buf.getvalue()) == (321, 123)


def test_png_size():
    ok, buf = cv2.imencode(".png", np.zeros((50, 70, 3), np.uint8))
    assert F.png_size(buf.tobytes()) == (70, 50)


def test_huge_frame_is_a_named_data_error_and_never_decoded(copy_episode, monkeypatch):
    ep = copy_episode("farm_1")
    target = ep / "frames" / "frame_1'0.jpg"
    target.write_bytes(_claiming(target.read_bytes(), 10_000, 10_000))
    huge, real = target.read_bytes(), cv2.imdecode

    def imdecode(buf, flags):
        assert bytes(buf) != huge, "decoded an oversized frame"
        return real(buf, flags)

    monkeypatch.setattr(cv2, "imdecode", imdecode)
    with pytest.raises(EpisodeError) as info:
        Frame.from_file(target, tick=5)  # the run's read path: checked on read, before any consumer decodes
    assert info.value.path == target
    assert ("frame 10000x10000 (100.0 MP) is larger than the limit of 16 MP (dataset.max_frame_pixels"
            in info.value.reason)
    with pytest.raises(EpisodeError, match="larger than the limit"):
        F.decode_frame(target)
    problems = [p for p in validate_episode(ep) if p.path == target]
    assert problems and "larger than the limit" in problems[0].reason  # the validator: same limit, same words


def test_the_limit_is_configurable(copy_episode, limit):
    ep = copy_episode("farm_1")
    f = ep / "frames" / "frame_0'0.jpg"
    Frame.from_file(f)  # 640x360 under the default
    limit(640 * 360 - 1)
    with pytest.raises(EpisodeError, match=r"640x360 .* limit of 0.230399 MP \(dataset.max_frame_pixels=230399\)"):
        Frame.from_file(f)
    assert any("larger than the limit" in p.reason for p in validate_episode(ep))
    limit(640 * 360)
    Frame.from_file(f)
    for bad in (0, -1, 1.5, True, "x"):
        with pytest.raises((ValueError, TypeError)):
            limit(bad)


def test_validator_cli_takes_the_limit(copy_episode, capsys):
    from tea.data.validate import main

    ep = copy_episode("farm_1")
    assert main([str(ep.parent)]) == 0
    assert main([str(ep.parent), "--max-frame-pixels", "1000"]) == 1
    assert "larger than the limit of 0.001 MP" in capsys.readouterr().out
    F.set_max_frame_pixels(None)


def test_a_png_over_the_limit_is_refused_before_decoding(limit):
    ok, buf = cv2.imencode(".png", np.zeros((40, 40, 3), np.uint8))
    limit(1000)
    with pytest.raises(EpisodeError, match="frame 40x40"):
        F.decode_frame_bytes(buf.tobytes())


def test_names_are_matched_whole(copy_episode, tmp_path):
    for bad in ("garden_8\n", "garden_8\n\n", "\ngarden_8"):
        with pytest.raises(ValueError, match="not of the form"):
            parse_episode_dir_name(bad)
    assert parse_episode_dir_name("garden_8") == ("garden", 8)
    ep = copy_episode("farm_1")
    (ep / "frames" / "frame_0'2.jpg\n").write_bytes(b"")
    listing = list_frames(ep / "frames")
    assert ep / "frames" / "frame_0'2.jpg\n" in listing.ignored
    copy_episode("garden_8\n")
    ds = load_dataset(ep.parent)
    assert ds.ids == ["farm_1"] and [e.episode for e in ds.errors] == ["garden_8\n"]


def test_load_errors_name_the_episode_not_the_file(copy_episode, tmp_path):
    ep = copy_episode("village_3")
    (ep / "info.json").write_text(json.dumps({"episode_id": "village_3"}))
    ds = load_dataset(ep.parent)
    (err,) = ds.errors
    assert err.path == ep / "info.json" and err.episode == "village_3"
    # whatever root the caller holds (relative, a symlink, another spelling), the error is the episode's
    assert error_episode(err, tmp_path / "elsewhere") == "village_3"
    missing = load_dataset(ep.parent, ids=["village_3", "farm_9"]).errors
    assert sorted(e.episode for e in missing) == ["farm_9", "village_3"]
