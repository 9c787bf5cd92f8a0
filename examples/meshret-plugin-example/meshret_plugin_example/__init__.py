"""An example meshret plugin (installed through the ``meshret.plugins`` entry-point group).

Importing this package registers

- the sensor layout ``dense_arms`` (:class:`~meshret_plugin_example.layouts.DenseArmsLayout`):
  the paper's grid with more ``l`` samples along the arm bones;
- the loss ``hand_speed`` (:class:`~meshret_plugin_example.losses.HandSpeedLoss`): the difference of
  the hands' speeds between the retargeted motion and the source.

meshret imports it on its own once the package is installed (``pip install -e
examples/meshret-plugin-example``); ``meshret components`` then shows both with the origin
``meshret-plugin-example``.
"""

from .layouts import DenseArmsLayout, dense_arms  # noqa: F401  (registers "dense_arms")
from .losses import HandSpeedLoss  # noqa: F401  (registers "hand_speed")

__version__ = "0.1.0"
__all__ = ["DenseArmsLayout", "dense_arms", "HandSpeedLoss"]
