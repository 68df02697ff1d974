"""NI-DAQmx backend against an autospec of the nidaqmx interpreter (as NI's own unit tests do):
exact channel, timing, read and write calls; faults become one sentence and a safe rig."""
from __future__ import annotations

from unittest import mock

import numpy as np
import pytest
from nidaqmx._base_interpreter import BaseInterpreter
from nidaqmx.constants import (
    ACExcitWireMode,
    AcquisitionType,
    BridgeConfiguration,
    BridgeElectricalUnits,
    BridgePhysicalUnits,
    Edge,
    ExcitationSource,
    FillMode,
    ForceUnits,
    LengthUnits,
    LVDTSensitivityUnits,
    TerminalConfiguration,
    VoltageUnits,
)
from nidaqmx.errors import DaqNotFoundError, DaqReadError

from drivers.base import BufferOverrun, DeviceLost, DriverMissing
from drivers.nidaq import (
    NiDaqBackend,
    RigConfigError,
    example_rig_config,
    load_rig_config,
    rig_config_from_dict,
)

pytestmark = pytest.mark.xdist_group("nidaq")


@pytest.fixture
def interpreter():
    interp = mock.create_autospec(BaseInterpreter, instance=True)
    handles = iter(f"task{k}" for k in range(100))
    interp.create_task.side_effect = lambda name: (next(handles), True)
    interp.get_task_attribute_string.return_value = "task"
    interp.internal_get_last_created_chan.side_effect = NotImplementedError
    with mock.patch("nidaqmx.utils._select_interpreter", autospec=True, return_value=interp):
        yield interp


def _fill_reads(interp, values):
    """read_analog_f64 fills the caller's array with rows `values` (per channel)."""
    def read(handle, n, timeout, fill_mode, array):
        for k, v in enumerate(values):
            array[k, :] = v
        return array, n
    interp.read_analog_f64.side_effect = read


def test_channels_timing_and_reads(interpreter):
    cfg = example_rig_config()
    be = NiDaqBackend(cfg)
    be.configure()
    ai, ao, do, speed = "task0", "task1", "task2", "task3"
    interpreter.create_ai_force_bridge_two_point_lin_chan.assert_called_once_with(
        ai, "cDAQ1Mod1/ai0", "force_N", -10000.0, 10000.0, ForceUnits.NEWTONS.value,
        BridgeConfiguration.FULL_BRIDGE.value, ExcitationSource.INTERNAL.value, 2.5, 350.0,
        0.0, 2.0, BridgeElectricalUnits.MILLIVOLTS_PER_VOLT.value, 0.0, 10000.0,
        BridgePhysicalUnits.NEWTONS.value, "")
    interpreter.create_ai_pos_lvdt_chan.assert_called_once_with(
        ai, "cDAQ1Mod2/ai0", "displacement_m", -0.025, 0.025, LengthUnits.METERS.value, 50.0,
        LVDTSensitivityUnits.MILLIVOLTS_PER_VOLT_PER_MILLIMETER.value,
        ExcitationSource.INTERNAL.value, 3.0, 2500.0, ACExcitWireMode.FOUR_WIRE.value, "")
    interpreter.create_ai_voltage_chan.assert_called_once_with(
        ai, "cDAQ1Mod3/ai0", "current_A", TerminalConfiguration.DEFAULT.value, -10.0, 10.0,
        VoltageUnits.VOLTS.value, "")
    interpreter.cfg_samp_clk_timing.assert_called_once_with(
        ai, 1000.0, "", Edge.RISING.value, AcquisitionType.CONTINUOUS.value, 10000)
    interpreter.create_ao_voltage_chan.assert_any_call(ao, "cDAQ1Mod4/ao0", "coil_setpoint",
                                                       0.0, 3.0, VoltageUnits.VOLTS.value, "")
    interpreter.create_do_chan.assert_called_once()
    assert interpreter.create_do_chan.call_args.args[:3] == (do, "cDAQ1Mod5/port0/line0",
                                                             "shaker_enable")

    be.start()
    interpreter.perform_bridge_offset_nulling_cal_ex.assert_called_once_with(ai, "force_N", False)
    interpreter.start_task.assert_called_once_with(ai)
    interpreter.write_analog_scalar_f64.assert_called_with(ao, True, 10.0, 0.0)   # 0 A first

    be.set_current(0.75)
    interpreter.write_analog_scalar_f64.assert_called_with(ao, True, 10.0, 1.5)  # 0.5 A/V
    be.set_motion(2.0, 0.01, 1.0)
    interpreter.write_analog_scalar_f64.assert_called_with(speed, True, 10.0, 2.0)

    _fill_reads(interpreter, [123.0, 0.004, 1.4])
    block = be.read(100)
    call = interpreter.read_analog_f64.call_args
    assert call.args[:4] == (ai, 100, 2.0, FillMode.GROUP_BY_CHANNEL.value)
    assert call.args[4].shape == (3, 100) and call.args[4].dtype == np.float64
    np.testing.assert_allclose(block.data["force_N"], 123.0)
    np.testing.assert_allclose(block.data["displacement_m"], 0.004)
    np.testing.assert_allclose(block.data["current_A"], 0.7)      # 1.4 V × 0.5 A/V
    np.testing.assert_allclose(block.data["command_A"], 0.75)
    np.testing.assert_allclose(block.time_s, np.arange(100) / 1000.0)
    block = be.read(100)
    assert block.time_s[0] == pytest.approx(0.1)                  # sample clock continues
    assert interpreter.read_analog_f64.call_args.args[4] is call.args[4]   # preallocated, reused

    be.safe_state()
    interpreter.write_analog_scalar_f64.assert_any_call(ao, True, 10.0, 0.0)
    assert interpreter.write_digital_lines.call_args.args[0] == do
    assert not interpreter.write_digital_lines.call_args.args[-1].any()   # enable dropped
    be.close()
    assert {c.args[0] for c in interpreter.clear_task.call_args_list} == {ai, ao, do, speed}


def test_dc_lvdt_is_scaled_in_software(interpreter):
    cfg = rig_config_from_dict({
        "force": {"physical_channel": "cDAQ1Mod1/ai0"},
        "displacement": {"physical_channel": "cDAQ1Mod2/ai1", "type": "dc_voltage",
                         "m_per_V": 0.0025, "offset_m": -0.001},
        "current_output": {"physical_channel": "cDAQ1Mod4/ao0"}})
    be = NiDaqBackend(cfg)
    be.configure()
    interpreter.create_ai_voltage_chan.assert_called_once_with(
        "task0", "cDAQ1Mod2/ai1", "displacement_m", TerminalConfiguration.DEFAULT.value, -10.0,
        10.0, VoltageUnits.VOLTS.value, "")
    be.start()
    _fill_reads(interpreter, [5.0, 2.0])
    block = be.read(10)
    np.testing.assert_allclose(block.data["displacement_m"], 0.004)
    np.testing.assert_allclose(block.data["current_A"], 0.0)      # no monitor: the command
    be.close()


def test_overrun_is_one_sentence_and_makes_safe(interpreter):
    be = NiDaqBackend(example_rig_config())
    be.start()
    be.set_current(1.0)
    interpreter.read_analog_f64.side_effect = DaqReadError(
        "The application is not able to keep up with the hardware acquisition.\nmore text",
        -200279, 0)
    with pytest.raises(BufferOverrun) as info:
        be.read(100)
    msg = str(info.value)
    assert "-200279" in msg and "\n" not in msg and "overflowed" in msg
    coil = [c.args[3] for c in interpreter.write_analog_scalar_f64.call_args_list
            if c.args[0] == "task1"]
    assert coil[-2:] == [2.0, 0.0]                  # 1 A (2 V), then 0 A after the fault
    be.close()


def test_vanished_device(interpreter):
    be = NiDaqBackend(example_rig_config())
    be.start()
    interpreter.read_analog_f64.side_effect = DaqReadError("Device cannot be accessed.", -201003, 0)
    interpreter.write_analog_scalar_f64.side_effect = DaqReadError("gone", -201003, 0)
    with pytest.raises(DeviceLost, match="stopped answering"):
        be.read(100)
    assert be.safe_state_errors                      # tried, failed, did not raise
    be.close()


def test_missing_driver(interpreter):
    interpreter.create_task.side_effect = DaqNotFoundError("no driver")
    be = NiDaqBackend(example_rig_config())
    with pytest.raises(DriverMissing, match="not installed"):
        be.configure()
    be.safe_state()                                   # no tasks: still safe to call


def test_rig_config_file(tmp_path):
    f = tmp_path / "rig.toml"
    f.write_text('sample_rate_Hz = 2000.0\n[force]\nphysical_channel = "cDAQ1Mod1/ai0"\n'
                 'capacity_N = 5000.0\n[displacement]\nphysical_channel = "cDAQ1Mod2/ai0"\n'
                 '[current_output]\nphysical_channel = "cDAQ1Mod4/ao0"\nA_per_V = 0.2\n')
    cfg = load_rig_config(f)
    assert cfg.sample_rate_Hz == 2000.0 and cfg.force.capacity_N == 5000.0
    assert cfg.current_monitor is None and cfg.current_output.A_per_V == 0.2
    f.write_text('[force]\nphysical_channel = "x"\n')
    with pytest.raises(RigConfigError, match="displacement"):
        load_rig_config(f)


def test_acquisition_through_the_ni_backend(interpreter, tmp_path):
    """The whole loop on the (mocked) NI rig: 0.1 s reads, current steps on the AO, velocity
    derived from the LVDT at compaction, 0 A at the end."""
    import sessions
    from workbench.acquire import run_acquisition
    from workbench.protocol import Protocol, Step

    clock = {"n": 0}

    def read(handle, n, timeout, fill_mode, array):
        t = (clock["n"] + np.arange(n)) / 1000.0
        clock["n"] += n
        array[0, :] = 200.0 * np.cos(2 * np.pi * 2.0 * t)        # force, N
        array[1, :] = 0.01 * np.sin(2 * np.pi * 2.0 * t)         # LVDT, m
        array[2, :] = 1.0                                         # monitor, V (0.5 A)
        return array, n

    interpreter.read_analog_f64.side_effect = read
    p = Protocol(steps=(Step(0.25, 2.0, 0.01, duration_s=1.0, settle_s=0.2),
                        Step(1.0, 2.0, 0.01, duration_s=1.0, settle_s=0.2)), ramp_s=0.2)
    r = run_acquisition(NiDaqBackend(example_rig_config()), p, tmp_path / "ni", fsync=False)
    assert r.status == "complete"
    reads = interpreter.read_analog_f64.call_args_list
    assert len(reads) == 24 and all(c.args[1] == 100 for c in reads)     # 10 reads per second
    coil = [c.args[3] for c in interpreter.write_analog_scalar_f64.call_args_list
            if c.args[0] == "task1"]
    assert coil[:3] == [0.0, 0.5, 2.0] and coil[-1] == 0.0                 # 0 A, 0.25 A, 1 A, … 0 A
    s = sessions.open_session(tmp_path / "ni")
    df = s.samples
    assert len(df) == 2400
    np.testing.assert_allclose(df["current_A"], 0.5)
    np.testing.assert_allclose(df["command_A"].iloc[:1200], 0.25)
    inner = df.iloc[50:1150]
    v_true = 0.01 * 2 * np.pi * 2.0 * np.cos(2 * np.pi * 2.0 * inner["time_s"])
    np.testing.assert_allclose(inner["velocity_m_s"], v_true, atol=2e-4)
    assert s.metadata["channels"]["force_N"]["physical"] == "cDAQ1Mod1/ai0"
    assert s.metadata["source"] == "nidaqmx"
