"""Gravity compensation of one arm, read from the MultibodyPlant it acts on."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_suture.systems.scratch import DeclarePlantScratch


def instance_velocity_indices(plant: MultibodyPlant, instance: ModelInstanceIndex) -> np.ndarray:
    """Indices into the plant's velocity vector of ``instance``'s velocities, in its order."""
    return plant.GetVelocitiesFromArray(instance, np.arange(plant.num_velocities(), dtype=float)).astype(int)


def instance_actuation_selector(plant: MultibodyPlant, instance: ModelInstanceIndex) -> np.ndarray:
    """Matrix S (nu_i × nv_i) taking the instance's generalized forces to its actuation input.

    Raises ValueError unless every velocity of the instance is driven by exactly one
    actuator of gear-free unit transmission (true of the PSM and MTM models).
    """
    B = plant.MakeActuationMatrix()
    v_inst = instance_velocity_indices(plant, instance)
    u_inst = [int(i) for i in plant.GetJointActuatorIndices(instance)]
    B_i = B[np.ix_(v_inst, u_inst)]
    if B_i.shape[0] != B_i.shape[1] or not np.allclose(B_i @ B_i.T, np.eye(len(v_inst))):
        raise ValueError(
            f"model instance {plant.GetModelInstanceName(instance)!r} is not fully actuated one-to-one"
        )
    return B_i.T


class GravityCompensation(LeafSystem):
    """Actuator efforts ``τ = −τ_g(q) − D v`` that hold one arm of a plant against gravity.

    ``τ_g`` is ``plant.CalcGravityGeneralizedForces`` at the arm's configuration (the
    plant's own masses); ``D`` an optional diagonal damping (N·m·s/rad) for a passive
    hold. Input ``state`` is the arm's ``[q; v]`` (the plant's
    ``get_state_output_port(instance)``); output ``actuation`` feeds
    ``get_actuation_input_port(instance)``.

    The plant Context it evaluates is per-Context scratch (:mod:`drake_suture.systems.scratch`);
    the system has no state.
    """

    def __init__(self, plant: MultibodyPlant, instance: ModelInstanceIndex, damping=None):
        super().__init__()
        self._plant = plant
        self._instance = instance
        self._nq = plant.num_positions(instance)
        self._nv = plant.num_velocities(instance)
        self._S = instance_actuation_selector(plant, instance)
        self._damping = np.zeros(self._nv) if damping is None else np.broadcast_to(
            np.asarray(damping, dtype=float), (self._nv,)).copy()
        if np.any(~np.isfinite(self._damping)) or np.any(self._damping < 0):
            raise ValueError(f"damping must be finite and >= 0; got {damping}")
        self._scratch = DeclarePlantScratch(self, plant)
        self._v_idx = instance_velocity_indices(plant, instance)
        self._state = self.DeclareVectorInputPort("state", self._nq + self._nv)
        self.DeclareVectorOutputPort("actuation", BasicVector(self._S.shape[0]), self._calc_actuation)

    def _calc_actuation(self, context, output):
        x = self._state.Eval(context)
        q, v = x[: self._nq], x[self._nq:]
        scratch = self._scratch(context)
        self._plant.SetPositions(scratch, self._instance, q)
        tau_g = self._plant.CalcGravityGeneralizedForces(scratch)[self._v_idx]
        output.SetFromVector(self._S @ (-tau_g - self._damping * v))
