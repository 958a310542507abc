"""The SAPIEN simulator: episodes, camera, flying suction gripper, pulls and success measures.

Modules (``world``, ``rollout``, ``episodes`` and ``bench`` import SAPIEN; the others do not):

- :mod:`~robmrag.sim.types`: the plain data contracts (CameraSpec, EpisodeSpec, Observation, ...);
- :mod:`~robmrag.sim.config`: SceneConfig, CameraConfig, RolloutConfig, EpisodeSamplingConfig;
- :mod:`~robmrag.sim.camera`: the frame convention, projection, rendering an Observation;
- :mod:`~robmrag.sim.world`: SimWorld (one renderer per process, one scene per episode);
- :mod:`~robmrag.sim.affordance`: the released GT affordance map and contact sampling;
- :mod:`~robmrag.sim.oracle`: the GT-normal oracle and a naive baseline action;
- :mod:`~robmrag.sim.rollout`: run_episode / rollout (straight pull, AIA);
- :mod:`~robmrag.sim.success`: success per delta and failure reasons;
- :mod:`~robmrag.sim.episodes`: sample_episode, accept_episode;
- :mod:`~robmrag.sim.bench`: bench_sim.
"""
