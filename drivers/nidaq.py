"""NI-DAQmx backend (CompactDAQ): load cell, LVDT, coil-current monitor and setpoint, shaker.

Configured from a rig TOML file (see `docs/results/rig.md` and `example_rig_config()`):

* load cell: a bridge channel, `add_ai_force_bridge_two_point_lin_chan` (two-point linear
  scale from the cell's rated output), tared by hardware offset nulling at start;
* LVDT: `add_ai_pos_lvdt_chan` (AC LVDT on an LVDT module), or a DC-output LVDT on
  `add_ai_voltage_chan` scaled here (m per V, offset);
* coil current monitor (optional): `add_ai_voltage_chan`, A per V; without it the recorded
  current is the command;
* coil current setpoint: `add_ao_voltage_chan` into a current driver (A per V);
* shaker (optional): a digital enable line and an AO speed setpoint (V per Hz).

All inputs share one hardware-timed task: `cfg_samp_clk_timing(rate, CONTINUOUS, buffer)`, read
by `AnalogMultiChannelReader.read_many_sample` into preallocated arrays, ~10 reads per second.
Faults become one-sentence `DaqFault`s: buffer overrun (−200279), a vanished device, or a
missing driver (`DaqNotFoundError`); `safe_state()` then sets 0 A and drops the shaker enable.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.base import (
    Backend,
    Block,
    BufferOverrun,
    ChannelCalibration,
    DaqFault,
    DeviceLost,
    DriverMissing,
)
from sessions.textfiles import read_toml

OVERRUN_CODES = {-200279}
# Device gone: cannot be accessed, invalid device, device GUID not found, transfer aborted,
# physical channel does not exist, device removed (cDAQ USB/Ethernet unplugged, power lost).
DEVICE_LOST_CODES = {-201003, -200220, -88705, -50405, -200170, -201401, -88709}


class RigConfigError(ValueError):
    pass


@dataclass(frozen=True)
class ForceConfig:
    physical_channel: str
    capacity_N: float = 10_000.0
    rated_output_mV_V: float = 2.0
    bridge_resistance_ohm: float = 350.0
    excitation_V: float = 2.5
    tare: bool = True
    calibration_date: str | None = None


@dataclass(frozen=True)
class DisplacementConfig:
    physical_channel: str
    type: str = "lvdt"                    # lvdt | dc_voltage
    range_m: float = 0.025
    sensitivity_mV_V_mm: float = 50.0     # lvdt
    excitation_V: float = 3.0             # lvdt
    excitation_Hz: float = 2500.0         # lvdt
    wire_mode: int = 4                    # lvdt: 4 or 5 wires
    m_per_V: float = 0.0025               # dc_voltage
    offset_m: float = 0.0                 # dc_voltage
    range_V: float = 10.0                 # dc_voltage
    calibration_date: str | None = None


@dataclass(frozen=True)
class CurrentMonitorConfig:
    physical_channel: str
    A_per_V: float = 0.5
    offset_A: float = 0.0
    range_V: float = 10.0
    calibration_date: str | None = None


@dataclass(frozen=True)
class CurrentOutputConfig:
    physical_channel: str
    A_per_V: float = 0.5
    max_A: float = 1.5


@dataclass(frozen=True)
class ShakerConfig:
    enable_line: str | None = None
    speed_channel: str | None = None
    V_per_Hz: float = 1.0
    max_V: float = 10.0


@dataclass(frozen=True)
class RigConfig:
    force: ForceConfig
    displacement: DisplacementConfig
    current_output: CurrentOutputConfig
    current_monitor: CurrentMonitorConfig | None = None
    shaker: ShakerConfig | None = None
    sample_rate_Hz: float = 1000.0
    buffer_s: float = 10.0
    read_timeout_s: float = 2.0
    limits: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


_SECTIONS = {"force": ForceConfig, "displacement": DisplacementConfig,
             "current_output": CurrentOutputConfig, "current_monitor": CurrentMonitorConfig,
             "shaker": ShakerConfig}


def rig_config_from_dict(data: dict[str, Any], source: str = "rig config") -> RigConfig:
    kwargs: dict[str, Any] = {}
    for name, cls in _SECTIONS.items():
        if name not in data:
            if name in ("force", "displacement", "current_output"):
                raise RigConfigError(f"{source}: missing section [{name}]")
            continue
        try:
            kwargs[name] = cls(**data[name])
        except TypeError as exc:
            raise RigConfigError(f"{source}: section [{name}]: {exc}") from None
    top = {k: v for k, v in data.items() if k not in _SECTIONS}
    unknown = set(top) - {"sample_rate_Hz", "buffer_s", "read_timeout_s", "limits"}
    if unknown:
        raise RigConfigError(f"{source}: unknown key(s) {', '.join(sorted(unknown))}")
    for key in ("sample_rate_Hz", "buffer_s", "read_timeout_s"):
        v = top.get(key, 1.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < math.inf):
            raise RigConfigError(f"{source}: {key} = {v!r} must be a positive number")
    rate = top.get("sample_rate_Hz", RigConfig.sample_rate_Hz)
    if rate > NiDaqBackend.max_sample_rate_Hz:
        raise RigConfigError(f"{source}: sample_rate_Hz = {rate:g} Hz is above the "
                             f"{NiDaqBackend.max_sample_rate_Hz:g} Hz the modules sample at")
    if not isinstance(top.get("limits", {}), dict):
        raise RigConfigError(f"{source}: [limits] must be a table of name = number")
    cfg = RigConfig(**kwargs, **top)
    if cfg.displacement.type not in ("lvdt", "dc_voltage"):
        raise RigConfigError(f"{source}: [displacement] type must be lvdt or dc_voltage")
    if cfg.displacement.wire_mode not in (4, 5):
        raise RigConfigError(f"{source}: [displacement] wire_mode must be 4 or 5")
    return cfg


def load_rig_config(path: str | Path) -> RigConfig:
    data = read_toml(path, "rig configuration", RigConfigError)
    return rig_config_from_dict(data, str(path))


def example_rig_config() -> RigConfig:
    """A cDAQ-9178 with NI-9237 (bridge), NI-9229/9215 (LVDT signal conditioner or DC LVDT),
    NI-9263 (AO) and NI-9472 (DO) — the layout docs/results/rig.md describes."""
    return RigConfig(
        force=ForceConfig("cDAQ1Mod1/ai0", capacity_N=10_000.0, rated_output_mV_V=2.0),
        displacement=DisplacementConfig("cDAQ1Mod2/ai0", type="lvdt", range_m=0.025),
        current_monitor=CurrentMonitorConfig("cDAQ1Mod3/ai0", A_per_V=0.5),
        current_output=CurrentOutputConfig("cDAQ1Mod4/ao0", A_per_V=0.5, max_A=1.5),
        shaker=ShakerConfig(enable_line="cDAQ1Mod5/port0/line0", speed_channel="cDAQ1Mod4/ao1"))


def driver_problem() -> str:
    """'' when the NI-DAQmx driver answers, else the one sentence the backend would raise (the
    Rig tab says it before the user picks the backend)."""
    try:
        import nidaqmx.system

        _ = nidaqmx.system.System.local().driver_version
        return ""
    except ImportError:
        return "the nidaqmx Python package is not installed, so the NI cDAQ backend cannot run"
    except Exception as exc:
        return str(_fault_from(exc, "looking for the NI-DAQmx driver"))


def _fault_from(exc: Exception, what: str) -> DaqFault:
    """One sentence for the user from a nidaqmx exception."""
    from nidaqmx.errors import DaqError, DaqNotFoundError

    if isinstance(exc, DaqNotFoundError):
        return DriverMissing("the NI-DAQmx driver is not installed on this computer, so the "
                             "nidaqmx backend cannot run (install NI-DAQmx, or use --backend sim)")
    code = getattr(exc, "error_code", None)
    if code in OVERRUN_CODES:
        return BufferOverrun(f"the DAQ buffer overflowed while {what} (NI-DAQmx error {code}): "
                             f"samples were read too slowly and some were lost")
    if code in DEVICE_LOST_CODES:
        return DeviceLost(f"the DAQ device stopped answering while {what} (NI-DAQmx error "
                          f"{code}): check the cDAQ's cable and power")
    if isinstance(exc, DaqError):
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return DaqFault(f"NI-DAQmx error {code} while {what}: {first}")
    return DaqFault(f"unexpected error while {what}: {type(exc).__name__}: {exc}")


class NiDaqBackend(Backend):
    name = "nidaqmx"
    provides_velocity = False                    # velocity is derived from the LVDT
    max_sample_rate_Hz = 50_000.0                # NI-9237 bridge module: 50 kS/s per channel

    def __init__(self, config: RigConfig, *, block_s: float = 0.1):
        super().__init__(config.sample_rate_Hz)
        self.config = config
        self.block_s = block_s
        self._ai = self._ao = self._do = None
        self._reader = self._ao_writer = self._speed_writer = self._do_writer = None
        self._speed_task = None
        self._buffers: dict[int, np.ndarray] = {}
        self._order: list[str] = []
        self.command_A = 0.0
        self.safe_state_errors: list[str] = []
        self.configured = False

    # --- set-up -----------------------------------------------------------------------------------
    def configure(self) -> None:
        if self.configured:
            return
        try:
            self._create_tasks()
        except DaqFault:
            self.close()
            raise
        except Exception as exc:
            self.close()
            raise _fault_from(exc, "configuring the DAQ channels") from None
        self.configured = True

    def _create_tasks(self) -> None:
        import nidaqmx
        from nidaqmx.constants import (
            ACExcitWireMode,
            AcquisitionType,
            BridgeConfiguration,
            BridgeElectricalUnits,
            BridgePhysicalUnits,
            ExcitationSource,
            ForceUnits,
            LengthUnits,
            LineGrouping,
            LVDTSensitivityUnits,
            TerminalConfiguration,
            VoltageUnits,
        )
        from nidaqmx.stream_readers import AnalogMultiChannelReader
        from nidaqmx.stream_writers import AnalogSingleChannelWriter, DigitalSingleChannelWriter

        cfg = self.config
        ai = nidaqmx.Task("workbench_ai")
        self._ai = ai
        f = cfg.force
        ai.ai_channels.add_ai_force_bridge_two_point_lin_chan(
            f.physical_channel, "force_N", min_val=-f.capacity_N, max_val=f.capacity_N,
            units=ForceUnits.NEWTONS, bridge_config=BridgeConfiguration.FULL_BRIDGE,
            voltage_excit_source=ExcitationSource.INTERNAL, voltage_excit_val=f.excitation_V,
            nominal_bridge_resistance=f.bridge_resistance_ohm, first_electrical_val=0.0,
            second_electrical_val=f.rated_output_mV_V,
            electrical_units=BridgeElectricalUnits.MILLIVOLTS_PER_VOLT, first_physical_val=0.0,
            second_physical_val=f.capacity_N, physical_units=BridgePhysicalUnits.NEWTONS)
        d = cfg.displacement
        if d.type == "lvdt":
            ai.ai_channels.add_ai_pos_lvdt_chan(
                d.physical_channel, "displacement_m", min_val=-d.range_m, max_val=d.range_m,
                units=LengthUnits.METERS, sensitivity=d.sensitivity_mV_V_mm,
                sensitivity_units=LVDTSensitivityUnits.MILLIVOLTS_PER_VOLT_PER_MILLIMETER,
                voltage_excit_source=ExcitationSource.INTERNAL, voltage_excit_val=d.excitation_V,
                voltage_excit_freq=d.excitation_Hz,
                ac_excit_wire_mode=(ACExcitWireMode.FOUR_WIRE if d.wire_mode == 4
                                    else ACExcitWireMode.FIVE_WIRE))
        else:
            ai.ai_channels.add_ai_voltage_chan(
                d.physical_channel, "displacement_m", terminal_config=TerminalConfiguration.DEFAULT,
                min_val=-d.range_V, max_val=d.range_V, units=VoltageUnits.VOLTS)
        self._order = ["force_N", "displacement_m"]
        m = cfg.current_monitor
        if m is not None:
            ai.ai_channels.add_ai_voltage_chan(
                m.physical_channel, "current_A", terminal_config=TerminalConfiguration.DEFAULT,
                min_val=-m.range_V, max_val=m.range_V, units=VoltageUnits.VOLTS)
            self._order.append("current_A")
        buffer = int(math.ceil(cfg.buffer_s * cfg.sample_rate_Hz))
        ai.timing.cfg_samp_clk_timing(cfg.sample_rate_Hz, sample_mode=AcquisitionType.CONTINUOUS,
                                      samps_per_chan=buffer)
        self._reader = AnalogMultiChannelReader(ai.in_stream)
        self._reader.verify_array_shape = False       # our buffers are shaped by construction

        o = cfg.current_output
        ao = nidaqmx.Task("workbench_coil")
        self._ao = ao
        ao.ao_channels.add_ao_voltage_chan(o.physical_channel, "coil_setpoint", min_val=0.0,
                                           max_val=o.max_A / o.A_per_V, units=VoltageUnits.VOLTS)
        self._ao_writer = AnalogSingleChannelWriter(ao.out_stream, auto_start=True)
        s = cfg.shaker
        if s is not None and s.enable_line:
            do = nidaqmx.Task("workbench_shaker_enable")
            self._do = do
            do.do_channels.add_do_chan(s.enable_line, "shaker_enable",
                                       line_grouping=LineGrouping.CHAN_PER_LINE)
            self._do_writer = DigitalSingleChannelWriter(do.out_stream, auto_start=True)
        if s is not None and s.speed_channel:
            sp = nidaqmx.Task("workbench_shaker_speed")
            self._speed_task = sp
            sp.ao_channels.add_ao_voltage_chan(s.speed_channel, "shaker_speed", min_val=0.0,
                                               max_val=s.max_V, units=VoltageUnits.VOLTS)
            self._speed_writer = AnalogSingleChannelWriter(sp.out_stream, auto_start=True)

    def start(self) -> None:
        self.configure()
        try:
            self._write_current(0.0)
            if self.config.force.tare:
                # hardware tare of the unloaded load cell, before the stroke starts
                self._ai.perform_bridge_offset_nulling_cal("force_N")
            self._ai.start()
        except Exception as exc:
            self.safe_state()
            raise _fault_from(exc, "starting the acquisition") from None
        self.started = True

    # --- acquisition ------------------------------------------------------------------------------
    def _buffer(self, n: int) -> np.ndarray:
        buf = self._buffers.get(n)
        if buf is None:
            buf = self._buffers[n] = np.zeros((len(self._order), n), dtype=np.float64)
        return buf

    def read(self, n_samples: int, timeout_s: float | None = None) -> Block:
        if not self.started:
            raise DaqFault("the DAQ was read before acquisition started")
        buf = self._buffer(n_samples)
        try:
            got = self._reader.read_many_sample(buf, number_of_samples_per_channel=n_samples,
                                                timeout=timeout_s or self.config.read_timeout_s)
        except Exception as exc:
            self.safe_state()
            raise _fault_from(exc, "reading samples") from None
        if got != n_samples:
            self.safe_state()
            raise DaqFault(f"the DAQ returned {got} of {n_samples} samples")
        first = self.samples_read
        t = self.next_time(n_samples)
        self.samples_read += n_samples
        rows = dict(zip(self._order, buf))
        data = {"force_N": rows["force_N"].copy()}
        d = self.config.displacement
        if d.type == "lvdt":
            data["displacement_m"] = rows["displacement_m"].copy()
        else:
            data["displacement_m"] = rows["displacement_m"] * d.m_per_V + d.offset_m
        m = self.config.current_monitor
        if m is not None:
            data["current_A"] = rows["current_A"] * m.A_per_V + m.offset_A
        else:
            data["current_A"] = np.full(n_samples, self.command_A)
        data["command_A"] = np.full(n_samples, self.command_A)
        return Block(first, t, data)

    # --- outputs ----------------------------------------------------------------------------------
    def _write_current(self, current_A: float) -> None:
        o = self.config.current_output
        if current_A < 0 or current_A > o.max_A:
            raise DaqFault(f"coil current {current_A:g} A is outside 0–{o.max_A:g} A of the driver")
        self._ao_writer.write_one_sample(current_A / o.A_per_V)
        self.command_A = float(current_A)

    def set_current(self, current_A: float) -> None:
        try:
            self._write_current(current_A)
        except DaqFault:
            raise
        except Exception as exc:
            self.safe_state()
            raise _fault_from(exc, "setting the coil current") from None

    def set_motion(self, frequency_Hz: float, amplitude_m: float, ramp_s: float) -> None:
        # The amplitude of a slider-crank rig is set mechanically (crank radius); the software
        # controls the speed (VFD setpoint, ramped by the drive itself) and the enable line.
        s = self.config.shaker
        if s is None:
            return
        try:
            if self._speed_writer is not None:
                self._speed_writer.write_one_sample(min(frequency_Hz * s.V_per_Hz, s.max_V))
            if self._do_writer is not None:
                self._do_writer.write_one_sample_one_line(frequency_Hz > 0)
        except Exception as exc:
            self.safe_state()
            raise _fault_from(exc, "commanding the shaker") from None

    def stop_motion(self) -> None:
        if self._do_writer is not None:
            self._do_writer.write_one_sample_one_line(False)
        if self._speed_writer is not None:
            self._speed_writer.write_one_sample(0.0)

    def safe_state(self) -> None:
        """0 A and shaker disabled; each step tried on its own, errors kept, never raised."""
        steps = []
        if self._ao_writer is not None:
            steps.append(("coil current to 0 A", lambda: self._ao_writer.write_one_sample(0.0)))
        if self._do_writer is not None:
            steps.append(("shaker enable off",
                          lambda: self._do_writer.write_one_sample_one_line(False)))
        if self._speed_writer is not None:
            steps.append(("shaker speed to 0", lambda: self._speed_writer.write_one_sample(0.0)))
        for what, fn in steps:
            try:
                fn()
            except Exception as exc:
                self.safe_state_errors.append(f"{what}: {exc}")
        self.command_A = 0.0

    def stop(self) -> None:
        if self._ai is not None and self.started:
            try:
                self._ai.stop()
            except Exception:
                pass
        self.started = False

    def close(self) -> None:
        self.safe_state()
        for task in (self._ai, self._ao, self._do, self._speed_task):
            if task is not None:
                try:
                    task.close()
                except Exception:
                    pass
        self._ai = self._ao = self._do = self._speed_task = None
        self._reader = self._ao_writer = self._do_writer = self._speed_writer = None
        self.configured = False

    def channels(self) -> dict[str, ChannelCalibration]:
        c = self.config
        f, d = c.force, c.displacement
        out = {
            "force_N": ChannelCalibration(
                "force_N", f.physical_channel, "force_bridge", "N",
                sensitivity=f.capacity_N / f.rated_output_mV_V, offset=0.0,
                range=(-f.capacity_N, f.capacity_N), calibration_date=f.calibration_date,
                extra={"sensitivity_units": "N per mV/V", "tare": f.tare,
                       "bridge_resistance_ohm": f.bridge_resistance_ohm,
                       "excitation_V": f.excitation_V}),
            "displacement_m": ChannelCalibration(
                "displacement_m", d.physical_channel, "lvdt" if d.type == "lvdt" else "dc_lvdt",
                "m", sensitivity=(d.sensitivity_mV_V_mm if d.type == "lvdt" else d.m_per_V),
                offset=0.0 if d.type == "lvdt" else d.offset_m, range=(-d.range_m, d.range_m),
                calibration_date=d.calibration_date,
                extra={"sensitivity_units": "mV/V/mm" if d.type == "lvdt" else "m/V"}),
        }
        m = c.current_monitor
        out["current_A"] = (ChannelCalibration("current_A", m.physical_channel, "voltage", "A",
                                               sensitivity=m.A_per_V, offset=m.offset_A,
                                               calibration_date=m.calibration_date)
                            if m else ChannelCalibration("current_A", "", "command", "A"))
        return out

    def rig_limits(self) -> dict[str, float]:
        return dict(self.config.limits)

    def hardware_limits(self) -> dict[str, tuple[float, str]]:
        cfg = self.config
        d = cfg.displacement
        stroke = d.range_m if d.type == "lvdt" else d.range_V * abs(d.m_per_V)
        return {"stroke_m": (stroke, "the displacement channel's range"),
                "force_N": (cfg.force.capacity_N, "the load cell's capacity"),
                "current_A": (cfg.current_output.max_A, "the current driver's max_A")}

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "rig_config": self.config.to_dict()}
