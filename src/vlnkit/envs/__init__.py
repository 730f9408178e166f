"""Batched discrete navigation envs over compiled Matterport nav-graphs.

``PanoramicEnv`` (pick a neighbouring viewpoint or STOP) and ``LowLevelEnv`` (MatterSim's
discretized move/turn/tilt) share ``BatchedNavEnv``'s Gymnasium-style ``reset``/``step``;
observation builders (``FeatureObservation``, ``ObjectObservation``) add keys, teachers give
shortest-path actions, wrappers add behaviour, and ``check_env`` certifies any env.
"""

from vlnkit.envs.base import BASE_KEYS, BatchedNavEnv, EnvConfig, EnvState, ObservationBuilder
from vlnkit.envs.checker import ConformanceError, EnvConformance, check_env
from vlnkit.envs.features import (
    FeatureObservation,
    FeatureStore,
    HDF5FeatureStore,
    InMemoryFeatureStore,
    TSVFeatureStore,
    angle_features,
)
from vlnkit.envs.lowlevel import LowLevelEnv
from vlnkit.envs.object_obs import ObjectObservation
from vlnkit.envs.panoramic import PanoramicEnv
from vlnkit.envs.tables import CompiledTables, compile_tables, navigable_locations, viewpoint_candidates
from vlnkit.envs.teachers import lowlevel_teacher, panoramic_teacher, shortest_path_actions
from vlnkit.envs.wrappers import EnvWrapper, TimeLimit

__all__ = [
    "BASE_KEYS",
    "BatchedNavEnv",
    "CompiledTables",
    "ConformanceError",
    "EnvConfig",
    "EnvConformance",
    "EnvState",
    "EnvWrapper",
    "FeatureObservation",
    "FeatureStore",
    "HDF5FeatureStore",
    "InMemoryFeatureStore",
    "LowLevelEnv",
    "ObjectObservation",
    "ObservationBuilder",
    "PanoramicEnv",
    "TSVFeatureStore",
    "TimeLimit",
    "angle_features",
    "check_env",
    "compile_tables",
    "lowlevel_teacher",
    "navigable_locations",
    "panoramic_teacher",
    "shortest_path_actions",
    "viewpoint_candidates",
]
