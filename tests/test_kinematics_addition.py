"""The angle-addition path of the batched kinematics equals the direct one (and one set at a time)."""

import numpy as np

from kincal.kinematics import point_in_world, propagate_frames, smr_positions, tool_point
from kincal.robot import rs10n


def test_addition_formulas_equal_direct_cosines():
    robot = rs10n()
    rng = np.random.default_rng(11)
    q = rng.uniform(-np.pi, np.pi, size=(17, 6))
    devs = rng.normal(scale=0.05, size=(9, 24))
    point = tool_point(robot)
    direct = point_in_world(propagate_frames(robot, q, devs, addition=False), point)
    added = point_in_world(propagate_frames(robot, q, devs, addition=True), point)
    np.testing.assert_allclose(added, direct, rtol=0, atol=1e-10)  # mm, on ~1000 mm positions
    # The public call (addition path for many sets x many poses) equals one set at a time (direct path).
    batched = smr_positions(robot, q, devs)
    single = np.stack([smr_positions(robot, q, devs[i]) for i in range(devs.shape[0])])
    np.testing.assert_allclose(batched, single, rtol=0, atol=1e-10)
    # One set or one pose keeps the direct form exactly.
    np.testing.assert_array_equal(smr_positions(robot, q, devs[0]), direct[0])
