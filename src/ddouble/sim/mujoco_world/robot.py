"""The A1 in a headless MuJoCo world (see :mod:`ddouble.sim.mujoco_world`)."""

from __future__ import annotations

import math

import numpy as np

from ddouble.robot.spec import RobotSpec
from ddouble.robot.types import RobotState, quat_to_matrix
from ddouble.sim.ground_truth import NOTHING, FootContact, FootGroundTruth, GroundTruthTracker
from ddouble.sim.mujoco_world.spec import a1_spec, configure_options, import_mujoco
from ddouble.sim.mujoco_world.terrain import MuJoCoTerrain, add_terrain
from ddouble.sim.readings import TrueBaseState
from ddouble.sim.simulated_a1 import SimulatedA1


class MuJoCoA1(SimulatedA1):
    """The A1 in a headless MuJoCo world; same interface as ``PyBulletA1``."""

    def _init_engine(self) -> None:
        self._mj = import_mujoco()
        self.built_terrain: MuJoCoTerrain | None = None
        self.model = None
        self.data = None
        self._viewer = None
        self._viewer_threads: list = []

    # -- setup ---------------------------------------------------------------------------
    def _build(self) -> None:
        mj = self._mj
        imp = self.imperfections
        if imp.foot_contact_stiffness_n_m > 0:
            raise ValueError(
                "Imperfections.foot_contact_stiffness_n_m is a PyBullet setting: MuJoCo's "
                "contacts are soft already (solref); leave it 0 on the mujoco backend"
            )
        spec = a1_spec(payload_kg=imp.payload_kg, foot_friction=imp.foot_friction, robot=self.robot)
        configure_options(spec, self.config.physics_rate_hz)
        layout = add_terrain(spec, self.terrain, friction_scale=imp.foot_friction)
        model = spec.compile()
        self.model, self.data = model, mj.MjData(model)
        self.built_terrain = layout.bind(model)
        name2id = mj.mj_name2id
        joint_ids = [name2id(model, mj.mjtObj.mjOBJ_JOINT, n) for n in self.robot.joint_names]
        self.joint_ids = joint_ids
        self._qpos_adr = np.array([model.jnt_qposadr[j] for j in joint_ids])
        self._dof_adr = np.array([model.jnt_dofadr[j] for j in joint_ids])
        free = name2id(model, mj.mjtObj.mjOBJ_JOINT, "base_free")
        self._base_qpos = int(model.jnt_qposadr[free])
        self._base_dof = int(model.jnt_dofadr[free])
        self.trunk_body_id = name2id(model, mj.mjtObj.mjOBJ_BODY, self.robot.base_link)
        self.foot_geom_ids = [
            name2id(model, mj.mjtObj.mjOBJ_GEOM, f"{foot}_sphere")
            for foot in self.robot.foot_frames
        ]
        self._leg_of_geom = {g: i for i, g in enumerate(self.foot_geom_ids)}
        self._geom_is_foot = np.zeros(model.ngeom, dtype=bool)
        self._geom_is_foot[self.foot_geom_ids] = True
        self._elliptic = model.opt.cone == mj.mjtCone.mjCONE_ELLIPTIC
        self._contacts_cache: tuple[int, np.ndarray, list[int | None]] | None = None

    @property
    def robot_mass_kg(self) -> float:
        """Total mass of the robot (trunk subtree) in the compiled model."""
        self._require()
        return float(self.model.body_subtreemass[self.trunk_body_id])

    def _require(self) -> None:
        if self.model is None:
            raise RuntimeError("simulation not started: call reset() first")

    def build_ground(self) -> None:
        """Build the world (robot and terrain: MuJoCo compiles them together)."""
        self._build()

    def _yaw_quat_xyzw(self, yaw_rad: float) -> np.ndarray:
        return np.array([0.0, 0.0, math.sin(yaw_rad / 2), math.cos(yaw_rad / 2)])

    def reset(self) -> RobotState:
        """(Re)build the world, place the A1 standing, return the first state."""
        self._close_viewer()  # (it shows the model it was opened on)
        self._build()
        pos, quat = self.start_base_pose()
        q0 = self.start_joint_angles()
        self.set_configuration(pos, quat, q0)
        self._start_run()
        self._tracker = _MuJoCoGroundTruthTracker(self.built_terrain, robot=self.robot)
        return self.read_state()

    def set_base_pose(self, position_world_m: np.ndarray, quat_xyzw: np.ndarray) -> None:
        """Place the trunk origin at ``position_world_m`` with orientation ``quat_xyzw``."""
        self._require()
        d, b = self.data, self._base_qpos
        x, y, z, w = (float(c) for c in quat_xyzw)
        d.qpos[b : b + 3] = position_world_m
        d.qpos[b + 3 : b + 7] = np.array([w, x, y, z]) / math.sqrt(x * x + y * y + z * z + w * w)
        d.qvel[self._base_dof : self._base_dof + 6] = 0.0
        self._forward()

    def set_configuration(
        self,
        position_world_m: np.ndarray,
        quat_xyzw: np.ndarray,
        q_rad: np.ndarray,
        dq_rad_s: np.ndarray | None = None,
    ) -> None:
        """Place the robot: trunk origin pose, joints in the code base's order (base at rest)."""
        self._require()
        self.data.qpos[self._qpos_adr] = q_rad
        self.data.qvel[self._dof_adr] = 0.0 if dq_rad_s is None else dq_rad_s
        self.set_base_pose(np.asarray(position_world_m, float), np.asarray(quat_xyzw, float))

    def _forward(self) -> None:
        self._mj.mj_forward(self.model, self.data)
        self._contacts_cache = None

    # -- stepping ------------------------------------------------------------------------
    def _joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos[self._qpos_adr], self.data.qvel[self._dof_adr]

    def _on_new_command(self) -> None:
        pass  # the torques are computed from ``self._active_cmd`` at every physics step

    def _physics_step_once(self) -> np.ndarray:
        q, dq = self._joint_states()
        tau = self._active_cmd.torque(q, dq, self.imperfections.torque_limit_nm)
        self.data.qfrc_applied[self._dof_adr] = tau
        self.before_physics_step()
        self._mj.mj_step(self.model, self.data)
        return tau

    def _after_physics_steps(self) -> None:
        # mj_step leaves positions, contacts and forces of the state *before* integration:
        # recompute them at the new state so that every reading below is consistent.
        self._forward()

    def before_physics_step(self) -> None:
        """Apply the soft tiles' spring-damper forces for the coming physics step."""
        if self.built_terrain is not None and self.built_terrain.tiles:
            self.built_terrain.apply_springs(self.data)

    # -- sensing -------------------------------------------------------------------------
    def _foot_contacts(self) -> tuple[np.ndarray, list[int | None]]:
        """(4,) summed normal force per foot and, per foot, the geom pushing hardest on it."""
        if self._contacts_cache is not None and self._contacts_cache[0] == self._physics_step:
            return self._contacts_cache[1], self._contacts_cache[2]
        d = self.data
        forces = np.zeros(self.robot.n_legs)
        best: list[int | None] = [None] * self.robot.n_legs
        best_force = np.full(self.robot.n_legs, -np.inf)
        n = d.ncon
        if n:
            contact = d.contact
            geoms = contact.geom[:n]
            adr = contact.efc_address[:n]
            if self._elliptic:
                # Elliptic cones: the first row of a contact is its normal force.
                normal = np.where(adr >= 0, d.efc_force[np.maximum(adr, 0)], 0.0)
            else:
                wrench = np.zeros(6)
                normal = np.zeros(n)
                for k in range(n):
                    if adr[k] >= 0:
                        self._mj.mj_contactForce(self.model, d, k, wrench)
                        normal[k] = wrench[0]
            for k in range(n):
                g1, g2 = int(geoms[k, 0]), int(geoms[k, 1])
                if self._geom_is_foot[g1]:
                    leg, other = self._leg_of_geom[g1], g2
                elif self._geom_is_foot[g2]:
                    leg, other = self._leg_of_geom[g2], g1
                else:
                    continue
                f = float(normal[k])
                forces[leg] += f
                if f > best_force[leg]:
                    best_force[leg], best[leg] = f, other
        self._contacts_cache = (self._physics_step, forces, best)
        return forces, best

    def true_base_state(self) -> TrueBaseState:
        """Ground-truth base pose and velocity (trunk origin, world frame)."""
        self._require()
        d, b, v = self.data, self._base_qpos, self._base_dof
        w, x, y, z = d.qpos[b + 3 : b + 7]
        quat = np.array([x, y, z, w])
        quat /= np.linalg.norm(quat)
        if quat[3] < 0:
            quat = -quat
        rot = quat_to_matrix(quat)
        # Free joint: linear velocity of the body origin in world axes, angular in body axes.
        return TrueBaseState(
            position_world_m=np.array(d.qpos[b : b + 3]),
            quat_xyzw=quat,
            lin_vel_world_m_s=np.array(d.qvel[v : v + 3]),
            ang_vel_world_rad_s=rot @ d.qvel[v + 3 : v + 6],
        )

    def foot_contact_forces(self) -> np.ndarray:
        """(4,) normal force on each foot, summed over its contact points, N."""
        self._require()
        return self._foot_contacts()[0].copy()

    def ground_truth(self) -> FootGroundTruth:
        """Per-foot ground truth now (see :mod:`ddouble.sim.ground_truth`)."""
        self._require()
        _, best = self._foot_contacts()
        return self._tracker.update_from_contacts(self.data, best, self.foot_positions_world())

    def foot_positions_world(self) -> np.ndarray:
        """(4, 3) true foot-centre positions."""
        self._require()
        return np.array(self.data.geom_xpos[self.foot_geom_ids])

    def _show(self) -> None:
        if self._viewer is None:
            from ddouble.sim.viewer import require_display

            require_display()
            import threading

            import mujoco.viewer

            from ddouble.sim.viewer import ViewerUnavailable

            before = set(threading.enumerate())
            try:
                self._viewer = mujoco.viewer.launch_passive(
                    self.model, self.data, show_left_ui=False, show_right_ui=False
                )
            except RuntimeError as exc:
                raise ViewerUnavailable(f"--gui: MuJoCo's viewer did not open ({exc})") from None
            # Its render thread, joined at close (exiting with it alive crashes in GLFW).
            self._viewer_threads = [t for t in threading.enumerate() if t not in before]
            self._viewer.cam.distance, self._viewer.cam.elevation = 1.4, -20.0
        if self._viewer.is_running():  # (closed by the user: the run goes on unseen)
            with self._viewer.lock():
                self._viewer.cam.lookat[:] = self.true_base_state().position_world_m
            self._viewer.sync()

    def _close_viewer(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            # The viewer's render thread ends after close(): join it, or the process can
            # crash on the way out (GLFW terminated under a live render loop).
            for thread in self._viewer_threads:
                thread.join(timeout=5.0)
            self._viewer = None

    def close(self) -> None:
        """Release the model and data (and close the viewer)."""
        self._close_viewer()
        self.model = None
        self.data = None
        self.built_terrain = None


class _MuJoCoGroundTruthTracker(GroundTruthTracker):
    """:class:`~ddouble.sim.ground_truth.GroundTruthTracker` reading MuJoCo contacts."""

    def __init__(self, built: MuJoCoTerrain, *, robot: RobotSpec) -> None:
        super().__init__(built, robot=robot)  # only ``built.terrain`` is used by the base class
        self.mj_built = built

    def update_from_contacts(
        self, data, best_geom: list[int | None], foot_positions_m: np.ndarray
    ) -> FootGroundTruth:
        """Label the feet from the geom carrying the largest normal force on each foot
        (``None``: the foot touches nothing)."""
        built = self.mj_built
        contacts: list[FootContact | None] = []
        for geom in best_geom:
            if geom is None:
                contacts.append(None)
            elif geom not in built.element_of_geom:
                contacts.append(FootContact(NOTHING))
            else:
                tile = built.tiles.get(geom)
                contacts.append(
                    FootContact(
                        built.element_of_geom[geom],
                        None if tile is None else tile.sinking(data)[0],
                        None if tile is None else tile.spec.stiffness_n_m,
                    )
                )
        return self.label(contacts, foot_positions_m)
