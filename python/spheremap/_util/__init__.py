"""Leaf helpers every layer of the package may use (they import nothing of ``spheremap`` but
the core): one atomic file writer and safe output names (:mod:`.files`), one provenance
collector (:mod:`.provenance`) and one timing helper (:mod:`.timing`)."""
