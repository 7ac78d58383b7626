"""Pictures of a result: a three-view PNG preview (:mod:`.png`) and a GLB scene (:mod:`.glb`)."""
