"""The report a person reads at a glance: :func:`~spheremap.report.main.run_report` (what
``spheremap report`` and ``make report`` run), its page (:mod:`.page`), its pictures
(:mod:`.figures`, :mod:`.error_maps`, :mod:`.diagnostics`, drawn as :mod:`.style` says) and
its speed-against-error part (:mod:`.sweep_section`)."""

from spheremap.report.main import (
    DEFAULT_SIZES,
    ReportConfig,
    ReportResult,
    parse_sizes,
    report_scene,
    resolve_environment,
    run_report,
)

__all__ = [
    "DEFAULT_SIZES",
    "ReportConfig",
    "ReportResult",
    "parse_sizes",
    "report_scene",
    "resolve_environment",
    "run_report",
]
