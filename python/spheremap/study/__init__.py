"""Analyses built on the renderers: the error by source (:mod:`.decomposition`), the
speed-against-error sweep (:mod:`.sweep`) and its headline figures (:mod:`.headline`), and
the per-vertex texgen study (:mod:`.vertex`). Numbers only: the pictures and pages are
:mod:`spheremap.report`'s."""
