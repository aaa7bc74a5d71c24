"""The stage firmware driven by a script (quad_bringup.stage_bench), and the simulator's stage config."""
from quad_bringup.stage_bench import (BAD_HEADERS, HOVER, KEY, OTHER_KEY, TS0, Gcs, ScriptedStage, armed_stage, bad_header_loss,  # noqa: F401
                                      flood_frames, flood_motors_off, genuine_stream, stage_cfg)
from quad_sim_node.pwm_stage import stage_core  # noqa: F401
