"""The per-object observation with GloVe name features: the builder ``vlnkit train --objects`` adds."""

from __future__ import annotations

from vlnkit.agents.encoders import object_name_vectors
from vlnkit.envs.object_instances import DEFAULT_MAX_OBJECTS, PanoramaObjectObservation
from vlnkit.scenes.objects import ObjectAnnotations


def panorama_objects(annotations: ObjectAnnotations, max_objects: int = DEFAULT_MAX_OBJECTS
                     ) -> PanoramaObjectObservation:
    """Up to ``max_objects`` objects per viewpoint, each with its 50-d GloVe name vector as feature."""
    return PanoramaObjectObservation(annotations, max_objects=max_objects, name_vectors=object_name_vectors)
