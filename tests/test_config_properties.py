"""Property-based tests: no config file or flag value ever gives a traceback, only Params or a clean error."""

import json
import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shrinkwarp import cli
from shrinkwarp.params import PARAM_NAMES, Params, ParameterError

scalars = st.one_of(
    st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.booleans(),
)
values = st.one_of(scalars, st.lists(scalars, max_size=4))
keys = st.one_of(st.sampled_from(PARAM_NAMES), st.sampled_from([k.replace("_", "-") for k in PARAM_NAMES]),
                 st.text("abcxyz_-", min_size=1, max_size=6))


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return str(v)


def _outcome(argv):
    args = cli.build_parser().parse_args(["run", *argv])
    try:
        return cli._params_from_args(args)[0]
    except ParameterError as exc:
        assert str(exc) and "\n" not in str(exc)
        return exc


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.dictionaries(keys, values, max_size=5), st.booleans())
def test_any_config_gives_params_or_one_line_error(tmp_path, table, in_run_table):
    text = "\n".join(f'"{k}" = {toml_value(v)}' for k, v in table.items())
    path = tmp_path / "c.toml"
    path.write_text(("[run]\n" if in_run_table else "") + text + "\n")
    result = _outcome(["--config", str(path)])
    assert isinstance(result, (Params, ParameterError))


flags = st.sampled_from([f for f in cli.FLAGS if f != "--device"])


@settings(max_examples=200, deadline=None)
@given(flags, st.text(max_size=12))
def test_any_flag_value_gives_params_or_one_line_error(flag, text):
    if text.startswith("-"):
        text = " " + text  # argparse would read it as an option
    assert isinstance(_outcome([f"{flag}={text}"]), (Params, ParameterError))
