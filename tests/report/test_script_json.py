import json

import pytest

from tea.report import script_json


@pytest.mark.parametrize("value", ["</script><script>alert(1)</script>", "<!--<script>", "a < b", "☘ \u2028 é", 3, None])
def test_script_json_round_trips_with_no_angle_bracket_left(value):
    text = script_json({"v": value, "list": [value]})
    assert "<" not in text
    assert json.loads(text) == {"v": value, "list": [value]}
