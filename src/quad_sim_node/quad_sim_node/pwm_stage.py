"""The onboard PWM stage in the simulator: the firmware itself (``firmware/pwm_stage``, the files the
board runs) behind a CPython hardware layer. One implementation: every HIL flight flies the firmware.

The layer gives the firmware what the board would: ``machine`` (fake_machine.FakeBoard: PWM, UART,
WDT, Pin, ADC) and a ticks_us clock driven by the simulator's time, started near the 2**30 µs
wraparound (``stage_board.ticks_start_us``) so that flights cross it. The radio is the PC's transport
(UDP or a serial pty, quad_bridge.mavlink_link); what arrives goes into the fake UART's bounded
receive buffer, as bytes into the RP2040's UART FIFO, and what the firmware writes goes out.
The firmware outputs pulses; the vehicle's true ESC curves (esc.py) turn them into thrust: physics
stays in the simulator, logic in the firmware.

A firmware exception is a board reset: the PWM pins go quiet (no pulses, no thrust) until the
watchdog's timeout has passed, then the firmware boots again, disarmed.
"""
from __future__ import annotations

import dataclasses
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from quad_common.config import ConfigError, Validated, param

from . import fake_machine


def firmware_dir() -> Path:
    """``$QUAD_SOSM_FIRMWARE``, else ``firmware/pwm_stage`` of the source tree this runs from, else the
    copy installed with the package (share/quad_sim_node/firmware/pwm_stage)."""
    env = os.environ.get("QUAD_SOSM_FIRMWARE")
    candidates = [Path(env)] if env else []
    candidates += [p / "firmware" / "pwm_stage" for p in Path(__file__).resolve().parents]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory("quad_sim_node")) / "firmware" / "pwm_stage")
    except Exception:   # not a colcon install (LookupError), or no ament index at all
        pass
    for c in candidates:
        if (c / "stage_core.py").is_file():
            return c
    raise ImportError("cannot find the stage firmware (firmware/pwm_stage); set QUAD_SOSM_FIRMWARE=/path/to/it")


FIRMWARE_DIR = firmware_dir()
if str(FIRMWARE_DIR) not in sys.path:
    sys.path.append(str(FIRMWARE_DIR))      # the firmware imports its modules by name, as on the board
import stage_board  # noqa: E402
import stage_config  # noqa: E402
import stage_core  # noqa: E402
import stage_pins  # noqa: E402

_KINDS = {"int": int, "float": float, "bool": bool}


def _validate_with_firmware(self) -> None:
    """Cross-field rules: the firmware's own check, so that both sides refuse the same files."""
    try:
        stage_config.check(dataclasses.asdict(self), skip=self._skip)
    except ValueError as e:
        raise ConfigError(f"{type(self).__name__}: {e}") from None


def _params_class(name: str, skip: tuple[str, ...], doc: str):
    fields = [(n, _KINDS[kind], param(text, unit, lo=lo, hi=hi))
              for n, kind, lo, hi, unit, text in stage_config.SPEC if n not in skip]
    cls = dataclasses.make_dataclass(name, fields, bases=(Validated,), frozen=True,
                                     namespace={"_validate": _validate_with_firmware, "_skip": skip,
                                                "__doc__": doc, "__module__": __name__})
    return cls


StageParams = _params_class(
    "StageParams", stage_config.LINK_KEYS,
    "The firmware's parameters in the simulator (section ``stage``); ids, signing and baud come from "
    "``stage_link``. Built from the firmware's own table (stage_config.SPEC).")
BoardStageParams = _params_class(
    "BoardStageParams", (),
    "The firmware's parameters for a real board (config/pwm_stage.yaml, section ``pwm_stage``), which "
    "`quadfly firmware install` writes to the board as stage_config.json.")


@dataclass(frozen=True)
class StageBoardParams(Validated):
    """The simulated board around the firmware."""

    ticks_start_us: int = param("ticks_us() at boot (the clock wraps at 2**30 µs: start near it to cross a "
                                "wraparound in flight)", "µs", lo=0, hi=fake_machine.TICKS_MAX)
    battery_v: float = param("battery voltage at the divider (constant in the simulator)", "V", lo=0.0, hi=60.0)


def firmware_config(stage, link) -> dict:
    """The firmware's config dict: the ``stage`` section plus ids, signing and baud from ``link``
    (a quad_bridge LinkParams: this side's ids, and the bridge's as its target)."""
    cfg = dataclasses.asdict(stage)
    cfg.update(system_id=link.system_id, component_id=link.component_id, gcs_system_id=link.target_system,
               gcs_component_id=link.target_component, link_id=link.link_id, require_signed=link.require_signed,
               baud=link.baud)
    return cfg


class EmulatedStage:
    """The firmware on a fake board, its UART on a real transport, its clock the caller's time."""

    def __init__(self, cfg: dict, board: StageBoardParams, transport, key: bytes | None):
        self.cfg = cfg
        self.board_params = board
        self.transport = transport
        self.key = key
        self.resets = 0
        self._dead_until_s: float | None = None
        self._boot(None)

    def _boot(self, now_s: float | None) -> None:
        """Power-up: a new board and firmware; its clock starts at the first step after ``now_s``."""
        self.board = fake_machine.FakeBoard()
        p = self.board_params
        fw_cfg = stage_config.check(self.cfg)
        self.board.adc_u16[stage_pins.BATTERY_ADC] = min(
            65535, int(round(p.battery_v / fw_cfg["battery_divider"] / fw_cfg["adc_ref_v"] * 65535)))
        self.clock = fake_machine.Clock(p.ticks_start_us)
        self._boot_s = now_s
        try:
            self.fw = stage_board.build(self.board, self.clock, self.cfg, self.key)
        except ValueError as e:
            raise ConfigError(str(e)) from None

    # --- what the simulator and the diagnostics read -------------------------------------------
    @property
    def state(self) -> str:
        return "RESET" if self._dead_until_s is not None else self.fw.state

    @property
    def armed(self) -> bool:
        return self._dead_until_s is None and self.fw.armed

    @property
    def counters(self) -> dict:
        return self.fw.counters

    @property
    def rejected(self) -> dict:
        r = self.fw.rejected_counts()
        if self.board.uart.overrun_bytes:
            r["uart_overrun_bytes"] = self.board.uart.overrun_bytes
        return r

    @property
    def pulses_us(self) -> list[float]:
        """What the four ESC pins carry [µs]; 0 while the board is in reset."""
        if self._dead_until_s is not None:
            return [0.0] * 4
        return [self.board.pwms[p].duty_ns() / 1000.0 for p in stage_pins.ESC]

    # --- the loop --------------------------------------------------------------------------------
    def step(self, now_s: float) -> list[float]:
        """Bytes in, one firmware step at ``now_s``, bytes out; the four pulses [µs]."""
        if self._boot_s is None:
            self._boot_s = now_s
        if self._dead_until_s is not None:
            if now_s < self._dead_until_s:
                self.transport.read(self.cfg["uart_rxbuf_bytes"])      # the radio talks to a board in reset
                return self.pulses_us
            self._dead_until_s = None
            self._boot(now_s)
        self.clock.set_us(self.board_params.ticks_start_us + int(round((now_s - self._boot_s) * 1e6)))
        uart = self.board.uart
        room = uart.rxbuf - uart.any()
        if room > 0:
            data = self.transport.read(room)
            if data:
                uart.inject(data)
        try:
            self.fw.step()
        except Exception:
            self.resets += 1
            self._dead_until_s = now_s + self.cfg["watchdog_timeout_s"]
            return self.pulses_us
        for frame in uart.take_tx():
            self.transport.write(frame)
        return self.pulses_us


def open_stage(stage, board: StageBoardParams, link) -> EmulatedStage:
    """The emulated stage on the link described by ``link`` (transport, key file, ids)."""
    from quad_bridge.mavlink_link import open_transport, read_key_file
    key = read_key_file(link.key_file) if link.key_file else None
    tr = open_transport(link.transport, udp_local=link.udp_local, udp_remote=link.udp_remote,
                        serial_device=link.serial_device, baud=link.baud)
    return EmulatedStage(firmware_config(stage, link), board, tr, key)


__all__ = ["StageParams", "BoardStageParams", "StageBoardParams", "EmulatedStage", "firmware_config", "open_stage",
           "FIRMWARE_DIR", "stage_core"]
