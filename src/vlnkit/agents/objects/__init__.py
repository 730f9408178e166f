"""Object modules that agents compose: OLC, object tokens, auxiliary heads, feature-level augmentation."""

from vlnkit.agents.objects.configuration_objects import OBJECT_FEATURE_DIM, ObjectModuleConfig
from vlnkit.agents.objects.inputs import object_inputs
from vlnkit.agents.objects.olc import OLC, angle_vector, masked_softmax

__all__ = ["OBJECT_FEATURE_DIM", "OLC", "ObjectModuleConfig", "angle_vector", "masked_softmax",
           "object_inputs"]
