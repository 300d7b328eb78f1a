"""The batched env against its committed reference (tests/data/batched_env_reference.json).

The file holds, per configuration of ``benchmarks.hash_batched_env`` (the training
formulation, actions beyond the box, the paper's clipped power mode, ``fleet`` and ``charger``
granularity of ``deadline`` with V2G, a SimBench network, exact AC), the SHA-256 of every
observation, reward, done flag and ``info`` value of a seeded run and the per-step sums of
rewards, safety costs and observations, recorded with
``python -m benchmarks.hash_batched_env --write tests/data/batched_env_reference.json``.

A change to the physics, the kernels, the schedule or the scenarios shows here: the sums must
agree to 1e-9 on any machine; the hash must agree exactly where the machine stamp (CPU model and
its vector flags, numpy, BLAS) is the recorded one. Elsewhere BLAS may choose other kernels for the LinDistFlow
product, whose last bits then differ; the test says so in a warning instead of failing. A change
that is meant to move the numbers re-records the file in the same commit.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from benchmarks.hash_batched_env import CONFIGS, machine_stamp, trajectory

REFERENCE = json.loads((Path(__file__).parent / "data" / "batched_env_reference.json").read_text())


def test_reference_covers_every_configuration():
    assert sorted(REFERENCE["configs"]) == sorted(CONFIGS)


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_batched_env_reproduces_its_committed_reference(name):
    fields, scale, _ = CONFIGS[name]
    record = REFERENCE["configs"][name]
    digest, sums = trajectory(fields, scale, record["steps"])
    assert sums["dones"] == record["dones"], f"{name}: episodes end at other steps than recorded"
    for key in ("reward", "cost", "obs"):
        np.testing.assert_allclose(sums[key], record[key], rtol=1e-9, atol=1e-9,
                                   err_msg=f"{name}: per-step {key} sums differ from the reference")
    if machine_stamp() == REFERENCE["machine"]:
        assert digest == record["hash"], f"{name}: same machine stamp, but the transitions' bits differ"
    elif digest != record["hash"]:
        warnings.warn(f"{name}: hash {digest} differs from the recorded {record['hash']} on another machine "
                      f"({machine_stamp()!r}, recorded on {REFERENCE['machine']!r}); the sums agree", stacklevel=1)
