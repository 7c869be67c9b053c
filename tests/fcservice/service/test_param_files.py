"""A `--params` file with a bad value is refused with one line naming the file and the parameter."""

from __future__ import annotations

import json

import pytest

from fcservice.service.params import ParamFileError, load_params


@pytest.mark.parametrize("content, message", [
    ({"FC_CTRL": "fast"}, "FC_CTRL must be a number, not 'fast'"),
    ({"FC_CTRL": True}, "FC_CTRL must be a number, not True"),
    ({"FC_TILT_MAX": [1]}, "FC_TILT_MAX must be a number, not [1]"),
    ({"FC_CTRL": 2.5}, "FC_CTRL is an integer, got 2.5"),
    ({"FC_NOPE": 1}, "no parameter 'FC_NOPE'"),
])
def test_a_bad_value_names_the_file_and_the_parameter(tmp_path, content, message):
    path = tmp_path / "params.json"
    path.write_text(json.dumps(content))
    with pytest.raises(ParamFileError) as info:
        load_params(path)
    text = str(info.value)
    assert str(path) in text and message in text and "\n" not in text
