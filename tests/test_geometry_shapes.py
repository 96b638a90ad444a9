"""jaxtyping shapes of the geometry package's public functions, checked at run time (beartype):
each function accepts arrays of its documented shapes and refuses others."""

import jax.numpy as jnp
import pytest
from beartype import beartype
from jaxtyping import TypeCheckError, jaxtyped

from occjax import geometry as geo
from occjax.geometry import crlb, residual

checked = lambda fn: jaxtyped(typechecker=beartype)(fn)

CAM = geo.pinhole(600.0, 400.0, 300.0, distortion=geo.RadialTangential(-0.1, 0.01))
PTS = jnp.array([[0.1, 0.2, 3.0], [-0.3, 0.1, 2.5], [0.0, 0.0, 3.0]])
RV, TV = jnp.array([0.1, -0.05, 0.02]), jnp.array([0.01, 0.02, -0.5])
OBS = geo.make_observations(jnp.full((3, 2), 400.0), PTS, sigma_px=0.5, imu_rp_rad=(0.1, 0.0), imu_sigma_rad=0.01)
R = geo.so3_exp(RV)
C = jnp.zeros(3)


def test_shapes_accepted():
    assert checked(geo.project)(PTS, RV, TV, CAM).shape == (3, 2)
    assert checked(geo.project)(PTS[None], RV, TV, CAM).shape == (1, 3, 2)  # leading dims broadcast
    assert checked(geo.project_camera_points)(PTS, CAM).shape == (3, 2)
    assert checked(geo.undistort)(jnp.ones((5, 2)), CAM).shape == (5, 2)
    assert checked(geo.normalised_rays)(jnp.ones((2, 4, 2)), CAM).shape == (2, 4, 2)
    assert checked(geo.world_to_camera)(PTS, RV, TV).shape == (3, 3)
    assert checked(residual.camera_points)(R, C, OBS).shape == (3, 3)
    e, z = checked(residual.reprojection_residuals)(R, C, CAM, OBS)
    assert e.shape == (3, 2) and z.shape == (3,)
    assert checked(residual.prior_residuals)(R, CAM, OBS).shape == (3,)
    assert checked(residual.residuals)(R, C, CAM, OBS).shape == (9,)
    assert checked(geo.Intrinsics.to_pixels)(CAM.intrinsics, jnp.ones((4, 2))).shape == (4, 2)
    assert checked(geo.Observations.whiten)(OBS, jnp.ones((3, 2))).shape == (3, 2)
    J = jnp.ones((9, 4)) + jnp.eye(9, 4)
    cov, cond = checked(crlb.inverse_information)(J)
    assert cov.shape == (4, 4) and cond.shape == ()
    assert checked(crlb.information)(lambda x: jnp.concatenate([x, x**2]), jnp.ones(3)).shape == (3, 3)


@pytest.mark.parametrize(
    "call",
    [
        lambda: checked(geo.project)(PTS[:, :2], RV, TV, CAM),  # points must be (..., 3)
        lambda: checked(geo.project)(PTS, RV[:2], TV, CAM),  # rvec (3,)
        lambda: checked(geo.undistort)(jnp.ones((5, 3)), CAM),  # pixels (..., 2)
        lambda: checked(geo.world_to_camera)(PTS, RV, jnp.ones(4)),
        lambda: checked(residual.residuals)(R[:2], C, CAM, OBS),  # R_cw (3, 3)
        lambda: checked(residual.camera_points)(R, jnp.ones(2), OBS),  # C (3,)
        lambda: checked(geo.Observations.whiten)(OBS, jnp.ones((3, 3))),
        lambda: checked(crlb.inverse_information)(jnp.ones(9)),  # a Jacobian is (m, k)
    ],
)
def test_shapes_refused(call):
    with pytest.raises(TypeCheckError):
        call()
