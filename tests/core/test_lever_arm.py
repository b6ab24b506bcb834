"""The tag's lever arm."""
import numpy as np

from h4lo.lever_arm import apply_lever_arm



def test_lever_arm_rotates_with_the_pose():
    xy = apply_lever_arm(np.array([[1.0, 2.0, np.pi / 2]]), (-0.14, 0.01))
    np.testing.assert_allclose(xy, [[1.0 - 0.01, 2.0 - 0.14]], atol=1e-12)
