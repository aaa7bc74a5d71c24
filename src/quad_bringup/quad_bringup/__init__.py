"""Orchestration of the quad_sosm suite: offline closed loops, the paper reproduction, benchmarks,
and the ``quadfly`` command line."""
