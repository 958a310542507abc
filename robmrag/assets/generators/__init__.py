"""One procedural generator per category, registered by name in :data:`GENERATORS`.

Importing this package registers all of them; :func:`robmrag.assets.generate_asset` writes one
instance as a PartNet-Mobility-style folder.
"""

from robmrag.assets.generators import devices, furniture, small  # noqa: F401  (registration)
from robmrag.assets.generators.base import (
    FAMILIES,
    GENERATORS,
    ObjectModel,
    PartSpec,
    finalize,
    register_generator,
)

__all__ = ["FAMILIES", "GENERATORS", "ObjectModel", "PartSpec", "finalize", "register_generator"]
