"""Ground truth from Mitsuba 3 (the ``reference`` extra): variant choice
(:mod:`.variant`), the one scene builder and its renders (:mod:`.scene`), meshes
(:mod:`.mesh`), sphere maps captured inside a scene (:mod:`.capture`), exact envmap lookups
(:mod:`.lookup`) and the reference cache (:mod:`.cache`).

Importing this package does not import Mitsuba: each function imports it when called, after
choosing the variant (``llvm_ad_rgb`` if a libLLVM >= 16 works here, else ``scalar_rgb``).
"""

from spheremap.mitsuba.variant import (
    MitsubaUnavailable,
    VariantFallbackWarning,
    choose_variant,
    mitsuba_info,
)

__all__ = ["MitsubaUnavailable", "VariantFallbackWarning", "choose_variant", "mitsuba_info"]
