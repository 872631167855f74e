"""Scenario files: validation names the line and the key; conditions match what they say."""

from __future__ import annotations

from pathlib import Path

import pytest

from esp32emu.scenario import ScenarioError, load_scenario, parse_condition, parse_scenario

EXAMPLES = sorted((Path(__file__).resolve().parents[2] / "examples").glob("*.toml"))


def _err(text: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, path="s.toml")
    return info.value


def test_every_example_parses() -> None:
    assert len(EXAMPLES) >= 13
    for path in EXAMPLES:
        sc = load_scenario(path)
        assert sc.steps, path


def test_valid_file_parses_to_steps() -> None:
    sc = parse_scenario(
        """
[scenario]
name = "x"
seed = 4
heartbeat_ms = 200

[[step]]
at = 1200
expect = { event = "ready" }
within = 2000

[[step]]
after = 50
send = ["H", "A"]

[[step]]
fault = "serial_drop"
params = { direction = "rx", rate = 0.5 }

[[step]]
send = "C100,0"
every = 100
for = 1000
""",
        path="s.toml",
    )
    assert (sc.name, sc.seed, sc.heartbeat_ms, sc.profile) == ("x", 4, 200.0, "esp32s3-balance")
    s1, s2, s3, s4 = sc.steps
    assert (s1.at, s1.within, s1.line, s1.value.name) == (1200.0, 2000.0, 7, "ready")
    assert (s2.after, s2.value) == (50.0, ["H", "A"])
    assert s3.params == {"direction": "rx", "rate": 0.5}
    assert (s4.every, s4.duration) == (100.0, 1000.0)
    assert s4.describe() == "send 'C100,0' every 100 ms for 1000 ms"


@pytest.mark.parametrize(
    ("text", "line", "key", "words"),
    [
        ("[[step]]\nsend = 'A'\n\n[[step]]\nat = 5\nfualt = 'rc_loss'\n", 6, "fualt", "unknown key 'fualt'"),
        ("[scenario]\nname = 'a'\nseed = 'x'\n", 3, "seed", "expected an integer"),
        ("[scenario]\nprofile = 'nope'\n[[step]]\nwait = 1\n", 2, "profile", "not found"),
        ("[[step]]\nsend = 'A'\nwait = 3\n", 3, "wait", "several actions"),
        ("[[step]]\nat = 1\n", 1, "", "no action"),
        ("[[step]]\nfault = 'rc_loss'\nparams = { rate = 1 }\n", 3, "params", "no parameter 'rate'"),
        ("[[step]]\nfault = 'bogus'\n", 2, "fault", "unknown fault 'bogus'"),
        ("[[step]]\nclear = 'bogus'\n", 2, "clear", "unknown fault"),
        ("[[step]]\nrc = { ch5 = 3000 }\n", 2, "rc", "ch5=3000: allowed 988 to 2012"),
        ("[[step]]\nrc = { ch17 = 1500 }\n", 2, "rc", "channel ch17: allowed ch1 to ch16"),
        ("[[step]]\nrc = { upp = true }\n", 2, "rc", "unknown key 'upp' (did you mean 'up'?)"),
        ("[[step]]\nexpect = { telemetry = { p = { abs_lt = 'a' } } }\n", 2, "expect", "expected a number"),
        ("[[step]]\nexpect = { telemetry = { p = { around = 1 } } }\n", 2, "expect", "unknown comparison"),
        ("[[step]]\nexpect = { event = 'armed', telemetry = {} }\n", 2, "expect", "exactly one of"),
        ("[[step]]\nsend = 'A'\nwithin = 10\n", 3, "within", "only applies"),
        ("[[step]]\nsend = 'A'\nevery = 10\n", 3, "every", "needs 'for'"),
        ("[[step]]\nat = 1\nafter = 2\nsend = 'A'\n", 3, "after", "not both"),
        ("[[step]]\nat = -5\nsend = 'A'\n", 2, "at", "must be"),
        ('[[step]]\nsend = "A\\nD"\n', 2, "send", "without '\\n'"),
        ("[[step]]\nhold = 120\n", 2, "hold", "out of range"),
        ("[[step]]\nrelease = false\n", 2, "release", "release = true"),
        ("[[step]]\nreset = 'hard'\n", 2, "reset", "allowed software"),
        ("[client]\ncommand = []\n", 2, "command", "non-empty list"),
        ("[client]\ncommand = 'x'\nexpect_exit = 'zero'\n", 3, "expect_exit", "expected an integer"),
        ("[client]\ncomand = 'x'\n", 2, "comand", "unknown key"),
        ("title = 'x'\n[[step]]\nwait = 1\n", 1, "title", "unknown top-level key"),
        ("[[step]\nsend = 'A'\n", 1, "", "not valid TOML"),
        ("[scenario]\nname = 'empty'\n", None, "", "nothing to run"),
        ("[[step]]\nexpect = { event = 'redy' }\n", 2, "expect", "unknown event 'redy' (did you mean 'ready'?)"),
        ("[[step]]\nexpect = { event = 'armed', source = 'rc' }\n", 2, "expect", "did you mean 'src'?"),
        ("[[step]]\nexpect = { telemetry = { pitch = { gt = 1 } } }\n", 2, "expect", "did you mean 'p'?"),
        ("[[step]]\nexpect = { telemetry = { stt = 'ARMED' } }\n", 2, "expect", "did you mean 'st'?"),
        ("[[step]]\nexpect = { motor = { left = 0 } }\n", 2, "expect", "did you mean 'l'?"),
        ("[[step]]\nexpect = { telemetry = { p = { gt = nan } } }\n", 2, "expect", "expected a finite number"),
        ("[[step]]\nexpect = { telemetry = { p = inf } }\n", 2, "expect", "can never be matched"),
        ("[[step]]\nwait = nan\n", 2, "wait", "expected a finite number, got nan"),
        ("[[step]]\nat = inf\nsend = 'A'\n", 2, "at", "expected a finite number, got inf"),
        ("[[step]]\nexpect = { event = 'ready' }\nwithin = inf\n", 3, "within", "expected a finite number"),
        ("[scenario]\ntimeout_s = nan\n[[step]]\nwait = 1\n", 2, "timeout_s", "expected a finite number"),
        ("[scenario]\ntimeout_s = -inf\n[[step]]\nwait = 1\n", 2, "timeout_s", "expected a finite number"),
    ],
)
def test_errors_name_line_and_key(text: str, line: int | None, key: str, words: str) -> None:
    err = _err(text)
    assert words in str(err)
    assert err.line == line
    assert err.key == key
    if line:
        assert str(err).startswith(f"s.toml:{line}: ")


@pytest.mark.parametrize(
    ("text", "key", "message"),
    [
        ("[[step]]\nwait = -5\n", "wait", "[[step]] #1: wait: must be ≥ 0, got -5"),
        ("[[step]]\nwait = 'x'\n", "wait", "[[step]] #1: wait: expected a number, got 'x'"),
        ("[[step]]\nheartbeat = -1\n", "heartbeat", "[[step]] #1: heartbeat: must be ≥ 0, got -1"),
        ("[[step]]\nhold = 120\n", "hold", "[[step]] #1: hold: deg=120: out of range, allowed -90 to 90 degrees"),
        ("[[step]]\npush = 'x'\n", "push", "[[step]] #1: push: ns='x': expected a number, allowed -1000 to 1000 N·s"),
        ("[[step]]\nsend = 'A'\nevery = 0\nfor = 5\n", "every", "[[step]] #1: every: must be ≥ 1, got 0"),
        ("[[step]]\nsend = 'A'\nevery = 5\nfor = -1\n", "for", "[[step]] #1: for: must be ≥ 0, got -1"),
        ("[scenario]\nheartbeat_ms = -1\n[[step]]\nwait = 1\n", "heartbeat_ms", "[scenario] heartbeat_ms: must be ≥ 0"),
        ("[scenario]\nprofile = 'nope'\n[[step]]\nwait = 1\n", "profile", "[scenario] profile: 'nope' not found"),
    ],
)
def test_a_bad_value_names_its_key_once(text: str, key: str, message: str) -> None:
    err = _err(text)
    assert err.key == key
    assert message in str(err)
    assert f"{key}: {key}" not in str(err) and f"{key}: {key} " not in str(err)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('[[step]]\nsend = "A\\rD"\n', "without '\\n' or '\\r'"),
        (
            "[[step]]\nfault = 'imu_noise'\nparams = { factor = '5' }\n",
            "params: imu_noise factor='5': expected a number",
        ),
    ],
)
def test_step_values_the_control_socket_refuses_are_refused_at_parse_time(text: str, words: str) -> None:
    assert words in str(_err(text))


def test_missing_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read scenario"):
        load_scenario(tmp_path / "nope.toml")


def test_client_command_string_is_split_and_cwd_is_the_file_dir(tmp_path: Path) -> None:
    f = tmp_path / "sub" / "c.toml"
    f.parent.mkdir()
    f.write_text("[client]\ncommand = \"{python} client.py --x 'a b'\"\nenv = { N = 3 }\n")
    sc = load_scenario(f)
    assert sc.client is not None
    assert sc.client.command == ["{python}", "client.py", "--x", "a b"]
    assert sc.client.cwd == str(f.parent.resolve())
    assert sc.client.env == {"N": "3"}


@pytest.mark.parametrize(
    ("cond", "item", "ok"),
    [
        ({"event": "armed", "src": "jetson"}, {"ev": "armed", "src": "jetson"}, True),
        ({"event": "armed", "src": "jetson"}, {"ev": "armed", "src": "rc"}, False),
        ({"event": "armed"}, {"ev": "arming", "src": "rc"}, False),
        ({"telemetry": {"st": "ARMED", "v": {"gt": 0.2}}}, {"st": "ARMED", "v": 0.3}, True),
        ({"telemetry": {"st": "ARMED", "v": {"gt": 0.2}}}, {"st": "ARMED", "v": 0.2}, False),
        ({"telemetry": {"p": {"abs_lt": 5}}}, {"p": -4.9}, True),
        ({"telemetry": {"p": {"abs_gt": 35}}}, {"p": -40.0}, True),
        ({"telemetry": {"p": {"lt": 5}}}, {"p": None}, False),  # NaN pitch is null on the wire
        ({"telemetry": {"st": {"in": ["ARMING", "ARMED"]}}}, {"st": "ARMING"}, True),
        ({"telemetry": {"ml": {"ge": -10, "le": 10}}}, {"ml": 11}, False),
        ({"telemetry": {"bat": 1}}, {"st": "ARMED"}, False),  # a field the item lacks
        ({"motor": {"l": 0, "r": 0}}, {"t": 5, "l": 0, "r": 0}, True),
        ({"motor": {"l": {"ne": 0}}}, {"t": 5, "l": 0, "r": 3}, False),
    ],
)
def test_conditions(cond: dict[str, object], item: dict[str, object], ok: bool) -> None:
    assert parse_condition(cond).match(item) is ok


def test_condition_describe_reads_like_the_file() -> None:
    c = parse_condition({"telemetry": {"st": "ARMED", "p": {"abs_lt": 5}, "v": {"gt": 0.2}}})
    assert c.describe() == "telemetry st=ARMED |p| < 5 v > 0.2"
    assert parse_condition({"event": "disarmed", "why": "tilt"}).describe() == "event disarmed why=tilt"


def test_loading_is_linear_in_the_number_of_steps() -> None:
    """20 000 steps once took 42 s (a table lookup scanned the file per step: quadratic).

    Relative to a baseline of 2 000 steps measured here: 10x the steps may cost ~10x the time;
    quadratic loading costs ~100x. The bound (40x) leaves room for a loaded machine.
    """
    import time

    def load(n: int) -> float:
        text = "[scenario]\nname = 'big'\n" + "[[step]]\nsend = 'H'\n" * n
        t0 = time.process_time()
        sc = parse_scenario(text, path="big.toml")
        took = time.process_time() - t0
        assert len(sc.steps) == n
        return took

    base = min(load(2_000) for _ in range(3))
    big = load(20_000)
    assert big < 40 * base, f"20000 steps {big:.2f} s vs 2000 steps {base:.3f} s"
