"""Fixtures shared by the systems' tests."""

import pytest
from pydrake.multibody.plant import MultibodyPlant

from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.station.arms import add_mtm


@pytest.fixture(scope="module")
def mtm_plant():
    """The MTM alone in a 1 ms discrete plant: ``(plant, instance)``."""
    plant = MultibodyPlant(0.001)
    instance = add_mtm(plant, X_W_MTM)
    plant.Finalize()
    return plant, instance
