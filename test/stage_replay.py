# Replays one recorded byte stream through the stage firmware and prints a transcript: per step the
# stage's time, state, the four pulses [ns] and the frames it sent (hex); at the end its counters.
# Runs unchanged under CPython and under MicroPython (test/js/run_micropython.mjs), so it stays inside
# what MicroPython runs. Under MicroPython the ticks arithmetic is MicroPython's own time.ticks_diff.
#
# Script (JSON): {"cfg": {...}, "key": HEX, "ticks0": int, "battery_u16": int,
#                 "steps": [[dt_us, HEX bytes arriving before the step, kill pin level], ...]}
import binascii
import json

import fake_machine
import stage_board
import stage_pins

try:
    import time
    _ticks_diff = time.ticks_diff        # MicroPython
except AttributeError:
    _ticks_diff = fake_machine.ticks_diff


class ReplayClock(fake_machine.Clock):
    def ticks_diff(self, a, b):
        return _ticks_diff(a, b)


def run(script):
    board = fake_machine.FakeBoard()
    board.adc_u16[stage_pins.BATTERY_ADC] = script["battery_u16"]
    board.pins[stage_pins.KILL] = 1
    clock = ReplayClock(script["ticks0"])
    key = binascii.unhexlify(script["key"]) if script["key"] else None
    stage = stage_board.build(board, clock, script["cfg"], key)
    lines = []
    for dt, rx, kill in script["steps"]:
        clock.advance_us(dt)
        board.pins[stage_pins.KILL] = kill
        if rx:
            board.uart.inject(binascii.unhexlify(rx))
        stage.step()
        tx = [binascii.hexlify(f).decode() for f in board.uart.take_tx()]
        pulses = [board.pwms[p].duty_ns() for p in stage_pins.ESC]
        lines.append("%d %s %s %s" % (stage.t_us, stage.state, ",".join([str(p) for p in pulses]), " ".join(tx)))
    c = stage.counters
    r = stage.rejected_counts()
    lines.append("counters " + " ".join(["%s=%d" % (k, c[k]) for k in sorted(c)]))
    lines.append("rejected " + " ".join(["%s=%d" % (k, r[k]) for k in sorted(r)]))
    return lines


def main(path):
    with open(path) as f:
        script = json.load(f)
    for line in run(script):
        print(line)


if __name__ == "__main__":
    import sys
    main(sys.argv[1])
