"""PyBullet backends: the simulated real robot (``sim``) and the double (``double``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ddouble.backends import Backend, RobotSetup

if TYPE_CHECKING:
    from ddouble.sim.imperfections import Imperfections
    from ddouble.sim.pybullet_world import PyBulletA1, SimConfig


def sim_config(setup: RobotSetup) -> SimConfig:
    """The simulator settings every simulated backend shares: rate and start pose."""
    from ddouble.sim.pybullet_world import SimConfig

    sc = setup.scenario
    return SimConfig(
        control_rate_hz=setup.control_rate_hz,
        start_xy_m=sc.start_xy_m,
        start_yaw_rad=sc.start_yaw_rad,
        gui=setup.gui,
    )


def imperfections(setup: RobotSetup) -> Imperfections:
    """The real robot's imperfections (seeded), or none (for ``setup.robot``)."""
    from ddouble.sim.imperfections import Imperfections

    robot = setup.robot
    if not setup.imperfect:
        return Imperfections.none(robot)
    return Imperfections.of(robot, seed=setup.seed).with_overrides(setup.imperfection_overrides)


class PyBulletReal(Backend):
    name = "sim"
    summary = "PyBullet on the true terrain, with the real robot's imperfections"
    ground_truth = True

    def make_robot(self, setup: RobotSetup) -> PyBulletA1:
        from ddouble.sim.pybullet_world import PyBulletA1

        self.options(setup.options)
        return PyBulletA1(
            sim_config(setup), setup.scenario.terrain, imperfections(setup), robot=setup.robot
        )


class PyBulletDouble(Backend):
    name = "double"
    summary = "PyBullet on the scenario's ideal rigid world, no imperfections"
    real_side = False
    ground_truth = True

    def make_robot(self, setup: RobotSetup) -> PyBulletA1:
        from ddouble.sim.imperfections import Imperfections
        from ddouble.sim.pybullet_world import PyBulletA1
        from ddouble.sim.terrain import ideal_terrain

        self.options(setup.options)
        return PyBulletA1(
            sim_config(setup),
            ideal_terrain(setup.scenario.terrain),
            Imperfections.none(setup.robot),
            robot=setup.robot,
        )
