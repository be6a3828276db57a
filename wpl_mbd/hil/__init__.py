"""Hardware in the loop: the FT 300 and the Sawyer as system-file components (``kind = "hil"``),
their simulator and digital twin, the real-time master with its safety layer and log.

Layer: above ``build`` (it builds systems), below ``cli``. Device facts: ``docs/hil.md``.
"""

from .factory import register_models as _register_models

_register_models()  # the registry's provider of kind "hil" (wpl_mbd.assembly.registry.PROVIDERS)
