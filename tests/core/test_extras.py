"""A missing optional package names the extra to install (one line), before any raw ModuleNotFoundError."""

import importlib.util

import pytest

from tea.core.errors import FatalError, MissingExtra, require_extra


@pytest.fixture
def without(monkeypatch):
    """``without(name)``: the module looks absent (find_spec finds nothing, and it is out of sys.modules, as
    when an earlier test imported it), until the test ends."""
    import sys

    real = importlib.util.find_spec
    gone: set[str] = set()

    def fake(name, *a, **kw):
        return None if name in gone else real(name, *a, **kw)

    def hide(name: str) -> None:
        gone.add(name)
        monkeypatch.delitem(sys.modules, name, raising=False)

    monkeypatch.setattr(importlib.util, "find_spec", fake)
    return hide


def test_require_extra_names_the_extra_and_what_needs_it(without):
    require_extra("anything", "hf", "json")  # present: nothing raised
    without("huggingface_hub")
    with pytest.raises(MissingExtra) as e:
        require_extra("segmenter=sam2", "hf", "torch", "huggingface_hub")
    msg = str(e.value)
    assert msg.startswith("segmenter=sam2 needs huggingface_hub, not installed: pip install -e \".[hf]\"")
    assert "\n" not in msg and isinstance(e.value, FatalError) and isinstance(e.value, ImportError)


@pytest.mark.parametrize("build, module, extra", [
    ("tea.vlm.hf:HFChatModel", "transformers", "hf"),
    ("tea.segment.sam2:Sam2Segmenter", "huggingface_hub", "hf"),
    ("tea.callbacks.trackers:WandbTracker", "wandb", "wandb"),
])
def test_components_name_their_extra(without, build, module, extra):
    import importlib

    mod, cls = build.split(":")
    target = getattr(importlib.import_module(mod), cls)
    importlib.import_module(module)  # as after an earlier test imported it
    without(module)
    with pytest.raises(MissingExtra, match=rf'needs {module}, not installed: pip install -e "\.\[{extra}\]"'):
        target()


@pytest.mark.parametrize("module", ["tenacity", "urllib3"])
def test_the_openai_compatible_backend_names_its_extra(without, module):
    import importlib

    from tea.vlm.openai_backend import OpenAIChatModel

    importlib.import_module(module)
    without(module)
    with pytest.raises(MissingExtra, match=rf'needs {module}, not installed: pip install -e "\.\[openai\]"'):
        OpenAIChatModel("m", base_url="http://127.0.0.1:9/v1")
