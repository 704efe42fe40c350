"""Lean Fetch envs: the four Fetch tasks of the paper with a step and reset that do little Python.

:func:`make_lean` builds a :class:`LeanFetchEnv` for ``FetchReach-v4``, ``FetchPush-v4``,
``FetchSlide-v4`` or ``FetchPickAndPlace-v4``.  It loads the very MuJoCo model file that
gymnasium-robotics 1.4.2 ships for the task, prepares it with the same sequence of simulator calls,
and computes the same step, reset, observation, reward and success, so that for the same reset
seeds and actions every observation, reward, ``terminated``, ``truncated`` and ``is_success`` is
bit-identical to ``gymnasium.make(env_id)`` (``tests/test_lean_fetch.py`` checks this on every
step).  The speed comes from doing that computation directly: body, site, joint and actuator ids
and the addresses of the values read are resolved once, the observation is filled in a buffer
laid out as the observation vector (the three Jacobian products land in their slots and are
scaled by dt in one operation), the Euler angles of the object and the goal distance of one step
are computed on Python floats where that rounds exactly like numpy, and the time limit is part of
the env (no wrappers).  ``benchmarks/bench_envs.py`` measures the gain.

What one step computes (the reference behaviour of gymnasium-robotics 1.4.2, reproduced as is):

* the action (shape (4,), else ``ValueError``) is clipped to the float32 box [-1, 1], keeping
  the numpy type promotion of the clip (a float32 action stays float32 until the mocap update);
* the mocap body welded to the gripper is moved to the welded body's position in ``data.xpos``
  plus ``0.05 * action[:3]``, and its quaternion is set to the body's quaternion *plus*
  (1, 0, 1, 0) (an addition, not an assignment: the gripper keeps its current orientation, MuJoCo
  normalises the sum).  In PickAndPlace ``data.xpos`` is the one of the previous step's last
  substep (see below), one substep old;
* PickAndPlace only: both finger actuators (position servos) get ``ctrl = qpos(finger) + action[3]``,
  a target relative to the finger's current position; Reach, Push and Slide have no actuators;
* ``n_substeps = 20`` calls of ``mj_step`` (one ``mj_step(nstep=20)``);
* Reach, Push, Slide: both finger joints are set back to 0 and ``mj_forward`` runs.  PickAndPlace
  has no such call, so its site positions and Jacobians are those MuJoCo computed at the start
  of the last substep, one substep older than ``qpos`` and ``qvel``;
* observation: grip site position, then for the object tasks the object site position, object
  minus grip, then the two finger joint positions, object Euler angles (from the site's rotation
  matrix), object linear velocity minus grip linear velocity, object angular velocity, grip
  linear velocity, finger joint velocities; velocities are Jacobian times ``qvel``, times
  dt = 20 * timestep (0.04 s).  The achieved goal is the object position (Reach: grip position);
* reward ``-(d > 0.05)`` and ``is_success = (d < 0.05)`` as float32, d the Euclidean goal
  distance (a hit is ``float32(-0.0)``; a NaN distance gives reward -0.0 and no success);
* ``terminated`` is always False, ``truncated`` is True from the 50th step after a reset on.

Reset: ``mj_resetData`` (which also moves the mocap body back to its model position), the saved
initial time, ``qpos`` and ``qvel``; for the object tasks the object's xy is drawn uniformly
within ``obj_range`` of the initial gripper xy until it is at least 0.1 away from it; ``mj_forward``;
then the goal: initial gripper position plus a uniform offset within ``target_range`` (object
tasks: plus ``target_offset``, at the table height, and PickAndPlace lifts it by U(0, 0.45) with
probability 1/2).  The draws are the same calls on the env's ``np_random`` in the same order.

The env has ``model``, ``data``, ``goal`` and ``_get_obs()``, so :class:`dher.online.diagnostic.StateIO`
restores and reads it as it does the reference env.  One difference of structure: the reference
is ``TimeLimit(OrderEnforcing(PassiveEnvChecker(env)))`` and its ``unwrapped.step`` never
truncates; here ``env.unwrapped is env`` and every ``step`` counts towards the time limit (the
diagnostic's rollouts ignore ``truncated``).  Stepping before the first reset raises
``gymnasium.error.ResetNeeded`` as the reference's order enforcing does.  No rendering.

As with the reference, a state restored by StateIO does not continue bit for bit as the original
trajectory did, on either env: the solver's warm start (``qacc_warmstart``) is not part of the
saved state, and in PickAndPlace the ``mj_forward`` of the restore brings the one-substep-old
positions of the step's observation up to date (the restored observation and the next mocap
target differ from the original's by up to about 1e-3).  Restored into the lean env and the
reference env with the same history, the two give the same observations bit for bit.

Stepping many envs at once through ``mujoco.rollout`` is not offered: the mocap target of every
step depends on the gripper pose after the previous one and Reach/Push/Slide need the finger reset
and ``mj_forward`` between steps, so a rollout could only batch the 20 substeps of one step over
envs, and on one or two cores (shared with training) threads have nothing to run on.
"""

from __future__ import annotations

import importlib.util
import math
import os
from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.registration import EnvSpec

__all__ = ["LEAN_IDS", "FetchTask", "LeanFetchEnv", "goal_distance", "make_lean"]


@dataclass(frozen=True)
class FetchTask:
    """The settings of one Fetch task (those of gymnasium-robotics 1.4.2's v4 envs)."""

    xml: str  # model file, in gymnasium-robotics' assets/fetch folder
    initial_qpos: tuple[tuple[str, float | tuple[float, ...]], ...]
    has_object: bool
    block_gripper: bool
    gripper_extra_height: float
    target_in_the_air: bool
    target_offset: float | tuple[float, float, float]
    obj_range: float
    target_range: float
    distance_threshold: float = 0.05
    n_substeps: int = 20
    max_episode_steps: int = 50


_ARM = (("robot0:slide1", 0.48), ("robot0:slide2", 0.0))
_TABLE_OBJECT = ("object0:joint", (1.25, 0.53, 0.4, 1.0, 0.0, 0.0, 0.0))

TASKS: dict[str, FetchTask] = {
    "FetchReach-v4": FetchTask(
        "reach.xml", (("robot0:slide0", 0.4049), *_ARM), has_object=False, block_gripper=True,
        gripper_extra_height=0.2, target_in_the_air=True, target_offset=0.0, obj_range=0.15, target_range=0.15),
    "FetchPush-v4": FetchTask(
        "push.xml", (("robot0:slide0", 0.405), *_ARM, _TABLE_OBJECT), has_object=True, block_gripper=True,
        gripper_extra_height=0.0, target_in_the_air=False, target_offset=0.0, obj_range=0.15, target_range=0.15),
    "FetchSlide-v4": FetchTask(
        "slide.xml", (("robot0:slide0", 0.05), *_ARM, ("object0:joint", (1.7, 1.1, 0.41, 1.0, 0.0, 0.0, 0.0))),
        has_object=True, block_gripper=True, gripper_extra_height=-0.02, target_in_the_air=False,
        target_offset=(0.4, 0.0, 0.0), obj_range=0.1, target_range=0.3),
    "FetchPickAndPlace-v4": FetchTask(
        "pick_and_place.xml", (("robot0:slide0", 0.405), *_ARM, _TABLE_OBJECT), has_object=True,
        block_gripper=False, gripper_extra_height=0.2, target_in_the_air=True, target_offset=0.0, obj_range=0.15,
        target_range=0.15),
}

#: The env ids :func:`make_lean` supports.
LEAN_IDS: tuple[str, ...] = tuple(TASKS)
#: The gymnasium-robotics release whose Fetch step this reproduces bit for bit.
REFERENCE_VERSION = "1.4.2"

_FRAME_SIZE = 480  # offscreen buffer size the reference sets on the model (no effect on physics)
_QUAT_DELTA = np.array([1.0, 0.0, 1.0, 0.0])  # added to the gripper quaternion at every step
_GRIPPER_ROTATION = np.array([1.0, 0.0, 1.0, 0.0])
_GRIPPER_OFFSET = (-0.498, 0.005, -0.431)  # set-up: mocap target relative to the grip site
_SETUP_STEPS = 10
_EPS4 = np.finfo(np.float64).eps * 4.0  # Euler angles: below this cos(pitch) counts as gimbal lock
_MISS, _HIT = np.float32(-1.0), -np.float32(0.0)  # the reference's rewards: -(d > thr) as float32
_SUCCESS, _FAILURE = np.float32(1.0), np.float32(0.0)


def fetch_assets_dir() -> str:
    """Folder of gymnasium-robotics' Fetch model files (found without importing the package)."""
    found = importlib.util.find_spec("gymnasium_robotics")
    if found is None or not found.submodule_search_locations:
        raise ImportError("the lean Fetch envs load gymnasium-robotics' model files: pip install gymnasium-robotics")
    return os.path.join(next(iter(found.submodule_search_locations)), "envs", "assets", "fetch")


def goal_distance(a: np.ndarray, b: np.ndarray) -> float:
    """||a - b|| of two 3-vectors as a Python float, bit-equal to ``np.linalg.norm(a - b, axis=-1)``.

    numpy reduces three squares left to right, ``(dx*dx + dy*dy) + dz*dz``, and Python floats are
    IEEE doubles with the same rounding (and ``math.sqrt`` is correctly rounded like ``np.sqrt``);
    the test file checks the equality on random vectors.
    """
    ax, ay, az = a.tolist()
    bx, by, bz = b.tolist()
    dx, dy, dz = ax - bx, ay - by, az - bz
    return math.sqrt(dx * dx + dy * dy + dz * dz)


class LeanFetchEnv(gym.Env):
    """One of the Fetch tasks (see the module docstring), time limit included.

    Args:
        env_id: one of :data:`LEAN_IDS`.
        max_episode_steps: the time limit (default: the task's, 50).
        full_forward: after the finger reset of Reach, Push and Slide, run the full ``mj_forward``
            as the reference does (default).  False: recompute only what the observation and the
            next action read, the kinematics and the centre-of-mass quantities (``mj_kinematics``,
            ``mj_comPos``), 3-5 % faster per step.  Observations, rewards and simulator states stay
            bit-identical (``mj_step`` recomputes every derived quantity from the state, and
            ``mj_forward`` leaves the solver's warm start alone), but between steps ``data``'s
            contacts, constraint forces, ``qacc`` and the other derived quantities are then those
            of the last substep, not of the state after the finger reset.
    """

    metadata = {"render_modes": [], "render_fps": 25}

    def __init__(self, env_id: str = "FetchPush-v4", max_episode_steps: int | None = None,
                 full_forward: bool = True):
        if env_id not in TASKS:
            raise ValueError(f"no lean Fetch env for {env_id!r}; supported: {', '.join(LEAN_IDS)}")
        task = TASKS[env_id]
        self.task = task
        self.env_id = env_id
        self.max_episode_steps = int(task.max_episode_steps if max_episode_steps is None else max_episode_steps)
        if self.max_episode_steps <= 0:
            raise ValueError(f"max_episode_steps must be positive, got {max_episode_steps}")
        self.full_forward = bool(full_forward)
        self.has_object = task.has_object
        self.block_gripper = task.block_gripper
        self.n_substeps = task.n_substeps
        self.distance_threshold = task.distance_threshold
        self.reward_type = "sparse"
        self.render_mode = None
        self.fullpath = os.path.join(fetch_assets_dir(), task.xml)
        self.model = m = mujoco.MjModel.from_xml_path(self.fullpath)
        self.data = mujoco.MjData(m)
        m.vis.global_.offwidth = _FRAME_SIZE
        m.vis.global_.offheight = _FRAME_SIZE
        self._resolve_ids()
        self._setup()
        self.goal = np.zeros(0)
        self._elapsed: int | None = None  # None until the first reset, as the reference's order enforcing

        n_obs = 25 if self.has_object else 10
        self._buf = np.zeros(n_obs)  # the observation of the current state, copied out at each read
        self._make_views()
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self._low, self._high = self.action_space.low.copy(), self.action_space.high.copy()
        inf_box = lambda n: gym.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
        self.observation_space = gym.spaces.Dict(
            {"desired_goal": inf_box(3), "achieved_goal": inf_box(3), "observation": inf_box(n_obs)})
        self.spec = EnvSpec(id=env_id, entry_point=f"{__name__}:LeanFetchEnv", max_episode_steps=self.max_episode_steps,
                            order_enforce=False, disable_env_checker=True, kwargs={"env_id": env_id})

    # ------------------------------------------------------------------ set-up
    def _id(self, kind, name: str) -> int:
        i = mujoco.mj_name2id(self.model, kind, name)
        if i < 0:
            raise ValueError(f"{self.fullpath}: no {kind.name[6:].lower()} named {name!r}")
        return int(i)

    def _resolve_ids(self) -> None:
        m = self.model
        site, joint = mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_JOINT
        self._grip_sid = self._id(site, "robot0:grip")
        self._obj_sid = self._id(site, "object0") if self.has_object else -1
        # the mocap bodies and the bodies welded to them
        welds = []
        for i in range(m.neq):
            if m.eq_type[i] != mujoco.mjtEq.mjEQ_WELD:
                continue
            b1, b2 = int(m.eq_obj1id[i]), int(m.eq_obj2id[i])
            mocap = int(m.body_mocapid[b1])
            body = b2
            if mocap == -1:
                mocap, body = int(m.body_mocapid[b2]), b1
            if mocap == -1:
                raise ValueError(f"{self.fullpath}: weld {i} holds no mocap body")
            welds.append((mocap, body))
        if len(welds) != 1 or m.nmocap != 1:
            raise ValueError(f"{self.fullpath}: expected one mocap body welded to the gripper, found {welds}")
        self._mocap_id, self._weld_body = welds[0]
        self._mocap_body = self._id(mujoco.mjtObj.mjOBJ_BODY, "robot0:mocap")
        # the gripper state of the observation: the last two joints named robot* (in id order)
        robot = [j for j in range(m.njnt) if mujoco.mj_id2name(m, joint, j).startswith("robot")]
        fingers = robot[-2:]
        self._finger_qadr = [int(m.jnt_qposadr[j]) for j in fingers]
        self._finger_dadr = [int(m.jnt_dofadr[j]) for j in fingers]
        # the joints locked at 0 after each step when the gripper is blocked
        self._lock_qadr = [int(m.jnt_qposadr[self._id(joint, n)])
                           for n in ("robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint")]
        self._obj_qadr = int(m.jnt_qposadr[self._id(joint, "object0:joint")]) if self.has_object else -1
        # actuators: (qpos address of the driven joint or -1 for a plain ctrl) for the first two
        if m.nu and m.nu < 2:
            raise ValueError(f"{self.fullpath}: the gripper action drives two actuators, the model has {m.nu}")
        self._ctrl_spec = [(int(m.jnt_qposadr[m.actuator_trnid[i, 0]]) if m.actuator_biastype[i] != 0 else -1)
                           for i in range(2 if m.nu else 0)]

    def _joint_width(self, jid: int) -> int:
        t = self.model.jnt_type[jid]
        return 7 if t == mujoco.mjtJoint.mjJNT_FREE else 4 if t == mujoco.mjtJoint.mjJNT_BALL else 1

    def _setup(self) -> None:
        """Initial configuration: the reference's sequence of simulator calls, in order."""
        m, d, task = self.model, self.data, self.task
        for name, value in task.initial_qpos:
            jid = self._id(mujoco.mjtObj.mjOBJ_JOINT, name)
            adr = int(m.jnt_qposadr[jid])
            d.qpos[adr: adr + self._joint_width(jid)] = np.array(value)
        for i in range(m.neq):  # welds with no offset
            if m.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
                m.eq_data[i, :7] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
        mujoco.mj_forward(m, d)
        mujoco.mj_forward(m, d)  # the reference runs it twice here (no state changes in between)
        offset = np.array([_GRIPPER_OFFSET[0], _GRIPPER_OFFSET[1], _GRIPPER_OFFSET[2] + task.gripper_extra_height])
        mocap = int(m.body_mocapid[self._mocap_body])
        d.mocap_pos[mocap] = offset + d.site_xpos[self._grip_sid]
        d.mocap_quat[mocap] = _GRIPPER_ROTATION
        for _ in range(_SETUP_STEPS):
            mujoco.mj_step(m, d, nstep=self.n_substeps)
        self.initial_gripper_xpos = d.site_xpos[self._grip_sid].copy()
        if self.has_object:
            self.height_offset = d.site_xpos[self._obj_sid][2]
        self.initial_time = d.time
        self.initial_qpos = d.qpos.copy()
        self.initial_qvel = d.qvel.copy()
        self._target_offset = np.asarray(task.target_offset, dtype=np.float64)

    def _make_views(self) -> None:
        """Views of the data arrays and of the observation buffer used at every step."""
        d, b = self.data, self._buf
        nv = self.model.nv
        self._qpos, self._qvel, self._ctrl = d.qpos, d.qvel, d.ctrl
        self._mocap_pos, self._mocap_quat = d.mocap_pos[self._mocap_id], d.mocap_quat[self._mocap_id]
        self._body_xpos, self._body_xquat = d.xpos[self._weld_body], d.xquat[self._weld_body]
        self._grip_xpos = d.site_xpos[self._grip_sid]
        self._jac_grip = np.zeros((3, nv))
        self._dt = self.n_substeps * self.model.opt.timestep
        if self.has_object:
            self._obj_xpos = d.site_xpos[self._obj_sid]
            self._obj_xmat = d.site_xmat[self._obj_sid]
            self._jacp_obj, self._jacr_obj = np.zeros((3, nv)), np.zeros((3, nv))
            self._atan = np.zeros(6)  # arctan2 arguments: (y0, y1, y2, x0, x1, x2)
            self._atan_y, self._atan_x, self._rot = self._atan[:3], self._atan[3:], np.zeros(3)
            # layout: grip 0:3, object 3:6, object-grip 6:9, fingers 9:11, euler 11:14,
            #         object velp - grip velp 14:17, object velr 17:20, grip velp 20:23, finger vel 23:25
            self._b_grip, self._b_obj, self._b_rel, self._b_euler = b[0:3], b[3:6], b[6:9], b[11:14]
            self._b_ovelp, self._b_ovelr, self._b_gvelp = b[14:17], b[17:20], b[20:23]
            self._b_scaled = b[14:25]
            self._finger_slots, self._finger_vel_slots = (9, 10), (23, 24)
            self._achieved = self._b_obj
        else:
            # layout: grip 0:3, fingers 3:5, grip velp 5:8, finger vel 8:10
            self._b_grip, self._b_gvelp, self._b_scaled = b[0:3], b[5:8], b[5:10]
            self._finger_slots, self._finger_vel_slots = (3, 4), (8, 9)
            self._achieved = self._b_grip

    # ------------------------------------------------------------------ observation
    def _fill(self) -> None:
        """Write the observation of the current simulator state into the buffer."""
        m, d, b, qpos, qvel = self.model, self.data, self._buf, self._qpos, self._qvel
        f0, f1 = self._finger_qadr
        v0, v1 = self._finger_dadr
        s0, s1 = self._finger_slots
        w0, w1 = self._finger_vel_slots
        self._b_grip[:] = self._grip_xpos
        b[s0], b[s1] = qpos[f0], qpos[f1]
        b[w0], b[w1] = qvel[v0], qvel[v1]
        mujoco.mj_jacSite(m, d, self._jac_grip, None, self._grip_sid)
        np.matmul(self._jac_grip, qvel, out=self._b_gvelp)
        if self.has_object:
            self._b_obj[:] = self._obj_xpos
            np.subtract(self._b_obj, self._b_grip, out=self._b_rel)
            mujoco.mj_jacSite(m, d, self._jacp_obj, self._jacr_obj, self._obj_sid)
            np.matmul(self._jacp_obj, qvel, out=self._b_ovelp)
            np.matmul(self._jacr_obj, qvel, out=self._b_ovelr)
            self._b_scaled *= self._dt
            np.subtract(self._b_ovelp, self._b_gvelp, out=self._b_ovelp)
            self._euler()
        else:
            self._b_scaled *= self._dt

    def _euler(self) -> None:
        """Euler angles of the object site's rotation matrix (the reference's convention).

        The products, sum and square root are exact IEEE operations on Python floats; the arctan2
        must be numpy's (on CPUs with AVX-512 numpy's vectorised arctan2 and libm's atan2 differ in
        the last bit for some inputs), and numpy's gives the same value for an element of a vector
        as for a scalar.
        """
        m00, m01, m02, m10, m11, m12, _, _, m22 = self._obj_xmat.tolist()
        cy = math.sqrt(m22 * m22 + m12 * m12)
        if cy > _EPS4:
            self._atan[:] = (m12, -m02, m01, m22, cy, m00)
            np.arctan2(self._atan_y, self._atan_x, out=self._rot)
            np.negative(self._rot, out=self._b_euler)
        else:  # gimbal lock: no roll, yaw from the second column
            self._atan[:] = (0.0, -m02, -m10, 1.0, cy, m11)
            np.arctan2(self._atan_y, self._atan_x, out=self._rot)
            np.negative(self._rot, out=self._b_euler)
            self._b_euler[0] = 0.0

    def _get_obs(self) -> dict[str, np.ndarray]:
        """The observation dict of the current simulator state and goal (fresh arrays)."""
        self._fill()
        return {"observation": self._buf.copy(), "achieved_goal": self._achieved.copy(),
                "desired_goal": self.goal.copy()}

    # ------------------------------------------------------------------ goal env API
    def compute_reward(self, achieved_goal, desired_goal, info=None) -> np.ndarray:
        """Sparse reward ``-(||ag - g|| > 0.05)`` as float32, vectorised over leading axes."""
        a, g = np.asarray(achieved_goal), np.asarray(desired_goal)
        if a.shape != g.shape:
            raise AssertionError(f"achieved_goal {a.shape} and desired_goal {g.shape} differ in shape")
        d = np.linalg.norm(a - g, axis=-1)
        return -(d > self.distance_threshold).astype(np.float32)

    def compute_terminated(self, achieved_goal, desired_goal, info=None) -> bool:
        return False

    def compute_truncated(self, achieved_goal, desired_goal, info=None) -> bool:
        return False

    @property
    def dt(self) -> float:
        """Seconds of simulated time per step."""
        return self.model.opt.timestep * self.n_substeps

    # ------------------------------------------------------------------ step / reset
    def step(self, action):
        if self._elapsed is None:
            raise gym.error.ResetNeeded("Cannot call env.step() before calling env.reset()")
        if np.shape(action) != (4,):
            raise ValueError("Action dimension mismatch")
        m, d = self.model, self.data
        a = np.clip(action, self._low, self._high)
        if self._ctrl_spec:
            g = 0.0 if self.block_gripper else float(a[3])
            qpos, ctrl = self._qpos, self._ctrl
            for i, adr in enumerate(self._ctrl_spec):
                ctrl[i] = qpos[adr] + g if adr >= 0 else g
        np.add(self._body_xpos, a[:3] * 0.05, out=self._mocap_pos)
        np.add(self._body_xquat, _QUAT_DELTA, out=self._mocap_quat)
        mujoco.mj_step(m, d, nstep=self.n_substeps)
        if self.block_gripper:
            qpos = self._qpos
            for adr in self._lock_qadr:
                qpos[adr] = 0.0
            if self.full_forward:
                mujoco.mj_forward(m, d)
            else:
                mujoco.mj_kinematics(m, d)
                mujoco.mj_comPos(m, d)
        self._fill()
        dist = goal_distance(self._achieved, self.goal)
        thr = self.distance_threshold
        self._elapsed += 1
        obs = {"observation": self._buf.copy(), "achieved_goal": self._achieved.copy(),
               "desired_goal": self.goal.copy()}
        return (obs, _MISS if dist > thr else _HIT, False, self._elapsed >= self.max_episode_steps,
                {"is_success": _SUCCESS if dist < thr else _FAILURE})

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.time = self.initial_time
        d.qpos[:] = self.initial_qpos
        d.qvel[:] = self.initial_qvel
        if m.na:
            d.act[:] = np.nan  # the reference assigns None (NaN) to the activations; no Fetch model has any
        if self.has_object:
            home = self.initial_gripper_xpos[:2]
            r = self.task.obj_range
            xy = home
            while np.linalg.norm(xy - home) < 0.1:
                xy = home + self.np_random.uniform(-r, r, size=2)
            d.qpos[self._obj_qadr: self._obj_qadr + 2] = xy
        mujoco.mj_forward(m, d)
        self.goal = self._sample_goal()
        self._elapsed = 0
        return self._get_obs(), {}

    def _sample_goal(self) -> np.ndarray:
        r = self.task.target_range
        goal = self.initial_gripper_xpos[:3] + self.np_random.uniform(-r, r, size=3)
        if self.has_object:
            goal += self._target_offset
            goal[2] = self.height_offset
            if self.task.target_in_the_air and self.np_random.uniform() < 0.5:
                goal[2] += self.np_random.uniform(0, 0.45)
        return goal

    def close(self) -> None:
        pass


def make_lean(env_id: str, max_episode_steps: int | None = None, full_forward: bool = True) -> LeanFetchEnv:
    """The lean env of ``env_id`` (one of :data:`LEAN_IDS`); ValueError for any other id.

    Used in place of ``gymnasium.make(env_id)``: same spaces, same time limit, no wrappers needed.
    """
    if env_id not in TASKS:
        raise ValueError(f"no lean Fetch env for {env_id!r}; supported: {', '.join(LEAN_IDS)}")
    import warnings
    from importlib.metadata import version

    have = version("gymnasium-robotics")
    if have != REFERENCE_VERSION:
        warnings.warn(f"the lean Fetch step reproduces gymnasium-robotics {REFERENCE_VERSION}; {have} is installed, "
                      "whose step may differ (tests/test_lean_fetch.py checks)", RuntimeWarning, stacklevel=2)
    return LeanFetchEnv(env_id, max_episode_steps=max_episode_steps, full_forward=full_forward)
