"""The kinematic world: forward kinematics along the joint path, a camera transform and noise.

No physics and no rendering: an action costs tens of microseconds, which is what makes the
paper's runs (about 30,000 observed actions per 10,000-game run) practical.

One execution: the arm moves unobserved to the action's start, then to its end with all joints
arriving together (:func:`world.sim.trajectory.joint_path`); the head sees the gripper centre of
every frame, in its own frame, through the noise model. A trajectory action (more than one
target) goes on from each target to the next the same way, observed throughout
(:func:`world.sim.trajectory.via_path`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from imitation_games.core.types import (
    ActionSpace,
    Calibration,
    FloatArray,
    UnreachableAction,
    Workspace,
    WorldInfo,
    check_action,
)
from imitation_games.world.sim.arm import (
    DEFAULT_ARM,
    DEFAULT_WORKSPACE,
    MOTOR_NAMES,
    ArmGeometry,
    forward_kinematics,
    inverse_kinematics,
)
from imitation_games.world.sim.noise import DEFAULT_NOISE, NoiseModel
from imitation_games.world.sim.trajectory import via_path

logger = logging.getLogger(__name__)

# Actions on the boundary of the reachable box must pass: clipping and sampling land exactly on
# it, and Workspace.contains allows the same slack.
_BOUNDARY_TOLERANCE = 1e-9


def point_name(index: int, count: int) -> str:
    """The name of an action's point ``index`` of ``count`` in a refusal: start, target i, end."""
    if index == 0:
        return "start"
    return "end" if index == count - 1 else f"target {index}"


def look_at_calibration(
    eye: Sequence[float], target: Sequence[float], *, up: Sequence[float] = (0.0, 0.0, 1.0)
) -> Calibration:
    """The calibration of a camera at ``eye`` (arm frame) whose optical axis points at ``target``.

    The camera frame is the usual one of OpenCV and of stereo reprojection: x to the right of
    the image, y down, z along the optical axis. ``up`` is the arm-frame direction that appears
    upwards in the image.
    """
    eye_array = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye_array
    norm = float(np.linalg.norm(forward))
    if norm == 0.0:
        raise ValueError("the camera cannot look at its own position")
    forward /= norm
    right = np.cross(forward, np.asarray(up, dtype=np.float64))
    norm = float(np.linalg.norm(right))
    if norm < 1e-9:
        raise ValueError("'up' must not be parallel to the optical axis")
    right /= norm
    down = np.cross(forward, right)
    # Columns are the camera axes in the arm frame, so rotation @ p_camera gives the arm frame.
    rotation = np.column_stack([right, down, forward])
    return Calibration(
        rotation=tuple((float(row[0]), float(row[1]), float(row[2])) for row in rotation),
        translation=(float(eye_array[0]), float(eye_array[1]), float(eye_array[2])),
    )


# The stereo head stands 0.8 m in front of the arm, a little to its left and above the
# workspace, looking back at the workspace's centre. Not axis-aligned on purpose: code that
# forgets the calibration, or applies it the wrong way round, gets visibly wrong points.
DEFAULT_CALIBRATION = look_at_calibration(eye=(0.80, 0.05, 0.30), target=(0.175, 0.0, 0.205))


class KinematicBackend:
    """A simulated arm and head that execute actions by kinematics alone.

    Implements :class:`world.world.Backend`. All options are keyword-only; ``calibration``
    defaults to :data:`DEFAULT_CALIBRATION`.
    """

    def __init__(
        self,
        *,
        world_id: str = "world-0",
        geometry: ArmGeometry = DEFAULT_ARM,
        workspace: Workspace = DEFAULT_WORKSPACE,
        noise: NoiseModel = DEFAULT_NOISE,
        calibration: Calibration | None = None,
        frame_rate: float = 25.0,
    ) -> None:
        if not (math.isfinite(frame_rate) and frame_rate > 0):
            raise ValueError(f"frame_rate must be a positive frames/s, not {frame_rate!r}")
        calibration = DEFAULT_CALIBRATION if calibration is None else calibration
        rotation = np.asarray(calibration.rotation, dtype=np.float64)
        if rotation.shape != (3, 3) or not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-9):
            raise ValueError("calibration.rotation must be a 3x3 orthonormal matrix")
        if np.linalg.det(rotation) < 0:
            raise ValueError("calibration.rotation is a reflection (det -1), not a rotation")
        self._geometry = geometry
        self._noise = noise
        self._frame_rate = float(frame_rate)
        if not np.all(np.asarray(workspace.low) < np.asarray(workspace.high)):
            raise ValueError(f"workspace low {workspace.low} must be below high {workspace.high}")
        _check_reachable(workspace, geometry)
        # The bounds the actions are checked against, slack included, computed once.
        self._low = np.asarray(workspace.low, dtype=np.float64) - _BOUNDARY_TOLERANCE
        self._high = np.asarray(workspace.high, dtype=np.float64) + _BOUNDARY_TOLERANCE
        self._limits_low = geometry.limits_array[:, 0] - _BOUNDARY_TOLERANCE
        self._limits_high = geometry.limits_array[:, 1] + _BOUNDARY_TOLERANCE
        # Arrays once here rather than through Calibration.to_camera's conversions per call;
        # the same formula: p_camera = (p_arm - translation) @ rotation.
        self._rotation = rotation
        self._translation = np.asarray(calibration.translation, dtype=np.float64)
        self._info = WorldInfo(
            world_id=world_id,
            backend="kinematic",
            workspace=workspace,
            joint_limits=geometry.joint_limits,
            calibration=calibration,
            frame_rate=self._frame_rate,
            noise=noise.settings(),
        )
        logger.debug("kinematic world %s ready: workspace %s, %s", world_id, workspace, noise)

    @property
    def info(self) -> WorldInfo:
        """What this world tells about itself."""
        return self._info

    @property
    def geometry(self) -> ArmGeometry:
        """The arm's dimensions, limits and speeds (read-only: the info is made from it)."""
        return self._geometry

    def joints_of(self, action: FloatArray, *, space: ActionSpace) -> FloatArray:
        """The joint vectors ``(K + 1, 6)`` (start, targets) of a valid, reachable ``action``.

        Raises :class:`world.types.InvalidAction` for what is not an action and
        :class:`world.types.UnreachableAction` for what the arm cannot do.
        """
        array = check_action(action, space)
        if space == "cartesian":
            outside = (array < self._low) | (array > self._high)
            # count_nonzero: a fraction of .any()'s overhead on a tiny array.
            if np.count_nonzero(outside):
                which = int(np.flatnonzero(outside.any(axis=1))[0])
                x, y, z = array[which]
                name = point_name(which, len(array))
                raise UnreachableAction(
                    f"the action's {name} point ({x:.4f}, {y:.4f}, {z:.4f}) lies"
                    f" outside the workspace {self._info.workspace.low} .."
                    f" {self._info.workspace.high}"
                )
            return inverse_kinematics(array, geometry=self._geometry)
        outside = (array < self._limits_low) | (array > self._limits_high)
        if np.count_nonzero(outside):
            which = int(np.flatnonzero(outside.any(axis=1))[0])
            motor = int(np.flatnonzero(outside[which])[0])
            low, high = self._geometry.joint_limits[motor]
            raise UnreachableAction(
                f"the action's {point_name(which, len(array))} {MOTOR_NAMES[motor]} target"
                f" {array[which, motor]:.4f} rad lies outside its limits [{low}, {high}]"
            )
        return array

    def path(self, action: FloatArray, *, space: ActionSpace) -> FloatArray:
        """The noise-free gripper path ``(T, 3)`` of ``action`` in the arm frame."""
        joints = self.joints_of(action, space=space)
        frames = via_path(joints, geometry=self._geometry, frame_rate=self._frame_rate)
        return forward_kinematics(frames, geometry=self._geometry)

    def observe(
        self, action: FloatArray, *, space: ActionSpace, rng: np.random.Generator
    ) -> FloatArray:
        """Execute ``action`` and return the head's observation ``(T, 3)``, camera frame, metres.

        Every random draw comes from ``rng``. Raises :class:`world.types.InvalidAction` for a
        wrong shape, a non-finite value or an unknown space, and
        :class:`world.types.UnreachableAction` for a Cartesian point outside the workspace or a
        motor target outside its limits.
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        camera = (self.path(action, space=space) - self._translation) @ self._rotation
        return self._noise.apply(camera, rng)


def _check_reachable(workspace: Workspace, geometry: ArmGeometry) -> None:
    """Refuse a workspace whose points the IK cannot reach within the limits.

    A grid with the corners, not a proof; the tests check the default box densely.
    """
    axes = [
        np.linspace(low, high, 7) for low, high in zip(workspace.low, workspace.high, strict=True)
    ]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    try:
        inverse_kinematics(grid, geometry=geometry)
    except UnreachableAction as exc:
        raise ValueError(f"the workspace is not reachable everywhere: {exc}") from None
