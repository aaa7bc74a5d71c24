# Board entry point (MicroPython runs main.py at boot): the stage with the real machine and clock.
import machine
import time

import stage_board

stage_board.main(machine, time)
