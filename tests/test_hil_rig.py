"""The rig emulator's measurement models, in-process (no sockets): 10 kHz grid, sensor error,
speculation, other units."""
from __future__ import annotations

import numpy as np
import pytest

from vrtcosim.hil.protocol import Channel, ChannelMap
from vrtcosim.hil.rig import Sensor, check_map, make_rig_model
from vrtcosim_fmus.thruster.physics import ThrusterParams, thrust_series

MS = 1_000_000


def thruster_rig(sensor=None, seed=0, outputs=("thrust_step_average", "thrust"), params=None, t0=0):
    cm = check_map("thruster", ChannelMap("thruster", ["voltage"], list(outputs)))
    rig = make_rig_model("thruster", cm, params or {}, sensor or Sensor(), np.random.default_rng(seed), t0, 10_000.0)
    rig.initial([0.0])
    return rig


def test_white_noise_has_the_stated_rms_per_sample():
    sigma = 0.05
    rig = thruster_rig(Sensor(noise=sigma))
    avg = np.array([rig.advance(k * MS, [0.0])[0][0] for k in range(1, 3001)])
    # the thruster is at rest: each frame is the mean of 10 samples of pure noise, std sigma/sqrt(10);
    # with 3000 frames the sample std is within 1/sqrt(2*3000) = 1.3 % of it (10 % = 7.7 sigma)
    assert abs(avg.std() / (sigma / np.sqrt(10)) - 1) < 0.10
    assert abs(avg.mean()) < 5 * sigma / np.sqrt(10 * 3000)


def test_linear_drift_and_random_walk():
    rig = thruster_rig(Sensor(drift=0.2))
    avg = np.array([rig.advance(k * MS, [0.0])[0][0] for k in range(1, 101)])
    t = (np.arange(100)[:, None] * 1e-3 + np.arange(10)[None, :] * 1e-4).mean(axis=1)  # sample times per frame
    np.testing.assert_allclose(avg, 0.2 * t, rtol=0, atol=1e-15)
    # random walk of 0.1 N/sqrt(s): one sample per 0.1 ms frame, increments of std 0.1*sqrt(1e-4) = 1e-3 N
    rig = thruster_rig(Sensor(walk=0.1))
    x = np.array([rig.advance(k * 100_000, [0.0])[0][0] for k in range(1, 20001)])
    assert abs(np.diff(x).std() / 1e-3 - 1) < 0.05  # 20000 increments: 0.5 % standard error
    with pytest.raises(ValueError, match="noise"):
        Sensor(noise=-1).validate()


def test_samples_lie_on_the_fixed_10khz_grid_whatever_the_intervals():
    # irregular intervals (as with --timebase wall): the frames' samples together are the samples
    # of the whole run on the grid n * 0.1 ms; a frame shorter than 0.1 ms without a sample holds
    rng = np.random.default_rng(5)
    ends = np.cumsum(rng.integers(20_000, 2_500_000, size=400))
    rig = thruster_rig()
    total, n_total, last = 0.0, 0, None
    grid = np.arange(0, ends[-1], 100_000)
    for a, b in zip(np.r_[0, ends[:-1]], ends):
        (avg, thrust), start, h, _ = rig.advance(int(b), [4.0])
        assert start == a and h == b - a
        n = int(np.sum((grid >= a) & (grid < b)))
        if n == 0:
            assert avg == last  # held reading
        total += avg * n
        n_total += n
        last = thrust
    ref = thrust_series(ThrusterParams(), grid * 1e-9, np.full(grid.size, 4.0))["thrust"]
    assert n_total == grid.size
    assert abs(total - ref.sum()) < 1e-9


def test_speculation_is_invisible():
    # the rig precomputes the next frame; committing or rolling back must give bit-identical readings
    a = thruster_rig(Sensor(noise=0.01, walk=0.05), seed=9)
    b = thruster_rig(Sensor(noise=0.01, walk=0.05), seed=9)
    va, vb = [], []
    for k in range(1, 300):
        V = 3.0 + np.sin(k / 30)
        va.append(a.advance(k * MS, [V])[0])
        vb.append(b.advance(k * MS, [V])[0])
        nxt = V if k % 3 else V + 1.0  # every third guess has the wrong inputs ...
        end = (k + 1) * MS if k % 5 else (k + 2) * MS  # ... every fifth the wrong end
        b.speculate(end, [3.0 + np.sin((k + 1) / 30) if nxt == V else nxt])
    assert va == vb


@pytest.mark.parametrize("model, ins, outs, params", [
    ("ocean", [], ["current_velocity", "current_acceleration"], {"seed": 3}),
    ("controller", ["position", "thrust"], ["voltage", "position_error"], {"K": 2.0}),
])
def test_other_units_are_their_own_physics(model, ins, outs, params):
    from vrtcosim.hil.unit import slave_class

    cm = check_map(model, ChannelMap(model, ins, outs))
    rig = make_rig_model(model, cm, params, Sensor(), np.random.default_rng(0), 0, 10_000.0)
    cls = slave_class(model)
    p = {v.name: v.start for v in cls.SPEC if v.causality == "parameter"}
    p.update(params)
    inputs = {v.name: v.start for v in cls.SPEC if v.causality == "input"}
    m = cls.make_model(p)
    m.validate()
    m.initialize(0.0, dict(inputs))
    assert rig.initial([0.0] * len(ins)) == [m.outputs(dict(inputs))[n] for n in outs]
    for k in range(1, 50):
        u = [0.01 * k, 0.1][: len(ins)]
        d = dict(inputs)
        d.update(zip(ins, u))
        got = rig.advance(k * MS, u)[0]
        m.step((k - 1) * MS / 1e9, MS / 1e9, d)  # the engine's t_ns / NS
        assert got == [m.outputs(d)[n] for n in outs]
        u_next = [0.01 * (k + 1), 0.1][: len(ins)]
        if k % 3:  # right guess: committed at the next advance
            rig.speculate((k + 1) * MS, u_next)
        else:  # wrong end / wrong inputs: rolled back
            rig.speculate((k + 2) * MS if k % 2 else (k + 1) * MS, [x + 1.0 for x in u_next])


def test_check_map_names_the_problem():
    with pytest.raises(ValueError, match="'thruster' has no input 'volts'"):
        check_map("thruster", ChannelMap("thruster", ["volts"], ["thrust"]))
    with pytest.raises(ValueError, match="'thruster' has no output 'voltage'"):
        check_map("thruster", ChannelMap("thruster", [], ["voltage"]))
    cm = check_map("thruster", ChannelMap("thruster", [Channel("voltage")], ["thrust"]))
    assert cm.inputs[0].unit == "V" and cm.outputs[0].unit == "N"  # the rig's own units
    rig = thruster_rig(params={"K_MC": 2.0, "nonsense": 1, "voltage": 1.0})
    assert rig.ignored == ["nonsense"] and set(rig.applied) == {"K_MC", "voltage"}
    with pytest.raises(ValueError, match="'V_max' = -1.0 must be > 0"):
        thruster_rig(params={"V_max": -1.0})
