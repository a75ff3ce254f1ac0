"""The daemon's state machines and payload schemas, without zenoh or a board."""

from __future__ import annotations

import json

import pytest

from microcmm import Machine
from microcmm.daemon import schema
from microcmm.daemon.schema import PayloadError
from microcmm.daemon.states import ActionSlot, LinkState, PositionState, StateError


def test_position_needs_homing_until_homing_ends():
    p = PositionState()
    assert p.words == "needs homing" and not p.known
    p.connected("needs homing")
    p.home_started()
    assert p.state == "homing" and not p.known  # accepted is not done
    with pytest.raises(StateError):
        p.home_started()  # no second homing while one runs
    with pytest.raises(StateError):
        p.unhomed()
    p.home_done()
    assert p.known and p.words == "homed"
    with pytest.raises(StateError):
        p.home_done()  # only a running homing ends


def test_position_after_reconnection_and_failures():
    p = PositionState()
    p.connected("re-established")
    assert p.known
    p.unhomed()
    assert p.state == "unknown"
    p.connected("lost")
    assert not p.known and p.words == "lost"
    p.home_started()
    p.home_failed()
    assert p.state == "unknown"
    p.connected("re-established")
    p.disconnected()
    assert not p.known
    with pytest.raises(StateError):
        p.connected("maybe")


def test_link_state():
    link = LinkState()
    assert not link.up
    link.connected()
    assert link.up
    with pytest.raises(StateError):
        link.connected()
    link.disconnected()
    link.disconnected()  # a lost link may be reported twice
    assert not link.up


def test_action_slot_refuses_a_second_action_and_stop_cancels():
    slot = ActionSlot()
    a = slot.take("move", {})
    with pytest.raises(StateError, match="busy: action 1 \\(move\\)"):
        slot.take("home", {})
    assert slot.cancel() is a and a.cancelled.is_set()
    slot.release(a)
    with pytest.raises(StateError):
        slot.release(a)
    b = slot.take("home", {})
    assert b.n == 2 and not b.cancelled.is_set() and slot.cancel() is b
    slot.release(b)
    assert slot.cancel() is None


SCHEMAS = schema.schemas_for(Machine.load())
GOOD = {"status": {}, "where": {}, "stop": {}, "clear_fault": {"code": 0}, "home": {},
        "jog": {"speed_mm_s": [0.5, 0, 0], "duration_ms": 200},
        "move": {"target_mm": [14.4, -217.7, -9.3], "tol_mm": 0.01},
        "probe": {"point_mm": [14.4, -217.7, -20.0], "direction": [0, 0, -1], "prepos_mm": 3.0}}
# every verb with fields: (field, value) of the wrong type and out of range
BAD_VALUES = {
    "clear_fault": [("code", "x"), ("code", 300), ("code", 1.5)],
    "jog": [("speed_mm_s", [1, 2]), ("speed_mm_s", [1e6, 0, 0]), ("duration_ms", 1.5), ("duration_ms", 70000),
            ("duration_ms", True)],
    "move": [("target_mm", "here"), ("target_mm", [1, 2, float("nan")]), ("target_mm", [1e9, 0, 0]),
             ("tol_mm", -1), ("strategy", "teleport"), ("speed_mm_s", 1e4)],
    "probe": [("direction", [0, 0, 0]), ("direction", None), ("prepos_mm", 1000), ("overtravel_mm", 100),
              ("point_mm", [1, 2, 3, 4]), ("feature", 5)],
}
REQUIRED = {"jog": "speed_mm_s", "move": "target_mm", "probe": "point_mm"}


def bad_payloads():
    """(verb, raw payload, the field the error must name) for every class and every verb."""
    for verb, good in GOOD.items():
        yield verb, "{not json", ""
        yield verb, "[1, 2, 3]", ""
        yield verb, '"home"', ""
        yield verb, json.dumps({**good, "bogus": 1}), "bogus"
        if verb in REQUIRED:
            yield verb, json.dumps({k: v for k, v in good.items() if k != REQUIRED[verb]}), REQUIRED[verb]
        for field, value in BAD_VALUES.get(verb, []):
            yield verb, json.dumps({**good, field: value}), field


def test_good_payloads_parse_with_defaults():
    for verb, good in GOOD.items():
        assert schema.parse(verb, json.dumps(good), SCHEMAS).items() >= good.items()
    assert schema.parse("home", "null", SCHEMAS) == {} and schema.parse("stop", b"", SCHEMAS) == {}
    probe = schema.parse("probe", json.dumps(GOOD["probe"]), SCHEMAS)
    assert probe["overtravel_mm"] == 2.0 and probe["feature"] == "" and "strategy" not in probe


@pytest.mark.parametrize(("verb", "payload", "field"), list(bad_payloads()))
def test_every_bad_payload_is_refused_naming_its_field(verb, payload, field):
    with pytest.raises(PayloadError) as info:
        schema.parse(verb, payload, SCHEMAS)
    reply = info.value.reply()
    assert reply["code"] == "bad_payload" and reply["field"] == field, reply
    assert reply["error"].startswith(f"{verb}: ") and len(reply["error"]) > len(verb) + 10, reply


def test_state_in_words():
    from cmmwire import table

    words = schema.state_words({"flags": table.STATE_MOVING | table.STATE_CONFIGURED, "homed": True,
                                "tip_mm": [1.0, 2.0, 3.0]})
    assert words == "homed, moving, tip (1.0000, 2.0000, 3.0000) mm"
    assert "fault" in schema.state_words({"flags": table.STATE_FAULT, "homed": False})
    homing = table.STATE_HOMING | table.STATE_MOVING | table.STATE_CONFIGURED
    assert schema.state_words({"flags": homing, "homed": True}) == "homing, moving"  # not "homed, homing"


def test_a_daemons_first_tip_estimate_imports_nothing():
    """An import on the link's path holds the GIL long enough to starve the heartbeats (a lazy
    import of scipy.optimize inside the first estimate tripped a 5x board's 100 ms dead-man
    once the CLI stopped importing everything at start): the daemon loads it all up front."""
    import subprocess
    import sys

    code = ("import sys\nimport microcmm.daemon.service\nfrom microcmm import Machine, estimate\n"
            "m = Machine.load()\nbefore = set(sys.modules)\n"
            "estimate.tip(m, [m.motor.home] * 3, [50.0] * 3)\n"
            "print(sorted(set(sys.modules) - before))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", r.stdout
