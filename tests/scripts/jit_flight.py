"""Fly the service's default core offline for a few seconds and write its log as JSON to argv[1].

Run by tests/test_jit.py twice, with the kernels compiled and with UUV_AUTOPILOT_JIT=0 (the
plain-Python fallback), to check the two fly the same numbers. The flight is the service's whole
core (estimator, BB+BSMC, allocation, ArduSub MANUAL_CONTROL output), fed the SITL's noisy
measurements at the service's stream rates and message resolution, and a batch of 8 noiseless
BB+BSMC vehicles (the laws' batch path)."""

from __future__ import annotations

import json
import sys

import numpy as np


def main(out: str) -> None:
    from autopilot import jit
    from autopilot.control import build_controller
    from autopilot.guidance import paper_circle
    from autopilot.service.config import load_service_config
    from autopilot.service.wiring import build_autopilot
    from sim.noise import SITL_NOISE
    from sim.plant import PAPER_SENSOR_NOISE_VARIANCE
    from sim.runner import RunSetup, run_many
    from sim.schedule import MeasurementSchedule

    config = load_service_config(None, {"mission.path": "paper_circle"})
    core = build_autopilot(config)
    schedule = MeasurementSchedule.from_streams(config.streams, PAPER_SENSOR_NOISE_VARIANCE)
    single = run_many(config.model(), [RunSetup.of(core, noise=SITL_NOISE, seed=5, schedule=schedule)],
                      4.0, 1.0 / config.rate)[0]
    model = config.model()
    start = np.random.default_rng(1).normal(scale=0.3, size=(8, 6))
    batch = run_many(model, [RunSetup(build_controller("BB+BSMC", model), paper_circle(), start)],
                     4.0, 0.01)[0]
    with open(out, "w", encoding="utf-8") as f:
        json.dump({"enabled": jit.ENABLED,
                   "single": {"state": single.state.tolist(), "tau": single.tau.tolist(),
                              "estimate": single.estimate.tolist(),
                              "sticks": single.internals["tau_cmd"].tolist()},
                   "batch": {"state": batch.state.tolist(), "tau": batch.tau.tolist()}}, f)


if __name__ == "__main__":
    main(sys.argv[1])
