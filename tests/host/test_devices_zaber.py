"""Commissioning a Zaber chain from the host (``microcmm devices zaber URL``) against the chain
emulator on a TCP port (the firmware's emulator under CPython, as ``microcmm board zaber`` serves
it): the chain listed with ids and firmware, homed, one stage moved; a chain with a stage missing
lists what answers; an error reply is a one-line error naming the stage, exit status 2."""

from __future__ import annotations

import json

from microcmm import Machine
from microcmm.devices.zaber_emulator import Emulator, chain_for
from tests.host.test_cli import run_cli

MICROSTEP = 0.09921875e-3


def test_the_chain_is_listed_homed_and_one_stage_moved():
    with Emulator(chain_for(Machine.load(), power_up_mm=(2.0, 3.0, 4.0))) as emu:
        r = run_cli("devices", "zaber", emu.url, "--home", "0", "--move", "2", "12.5", "--json")
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)
        assert [(s["number"], s["device_id"], s["firmware"], s["status"]) for s in out["stages"]] == [
            (k, 6320, "6.23", "idle") for k in (1, 2, 3)]
        mo = Machine.load().motor  # the settings as the stages hold them (the emulator's units: microsteps/s, /s²)
        assert {(s["speed"], s["acceleration"]) for s in out["stages"]} == {
            (int(mo.max_speed / mo.microstep), int(mo.max_accel / mo.microstep))}
        assert out["homed"] == {"1": 0, "2": 0, "3": 0}
        assert out["moved"]["position"] == round(12.5 / MICROSTEP)
        # the stages stand where they were told: listed again, the positions are the stages' own
        again = json.loads(run_cli("devices", "zaber", emu.url, "--json").stdout)
        assert [s["position"] for s in again["stages"]] == [0, round(12.5 / MICROSTEP), 0]
        r = run_cli("devices", "zaber", emu.url, "--move", "3", "500")
        assert r.returncode == 2 and "zaber stage 3: target position out of range" in r.stderr, r.stderr


def test_a_chain_with_a_stage_missing_lists_what_answers():
    chain = chain_for(Machine.load())
    chain.stages[1].gone = True
    with Emulator(chain) as emu:
        out = json.loads(run_cli("devices", "zaber", emu.url, "--json").stdout)
        assert [s["number"] for s in out["stages"]] == [1, 2]  # the chain numbers itself by place
        r = run_cli("devices", "zaber", emu.url, "--move", "3", "1.0")
        assert r.returncode == 2 and "stage 3 is not on the chain (stages [1, 2])" in r.stderr, r.stderr
