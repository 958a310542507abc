"""robmrag: the reference implementation of RobMRAG as a reproducible benchmark.

Zero-shot robotic manipulation through multimodal retrieval-augmented generation with 3D
Gaussian-splatting pose refinement, evaluated in the SAPIEN simulator. Subpackages follow the
steps of the method: ``assets``, ``sim``, ``kb``, ``encoders``, ``retrieval``, ``refine``,
``generate``, ``evaluate`` and ``report``; ``config`` maps ``params.yaml`` onto frozen dataclasses.
"""

__version__ = "0.1.0"
