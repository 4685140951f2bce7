"""The report's HTML page: self-contained (PNGs as data URIs, inline CSS, no scripts), readable
at a glance — the verdict first, then the ground-truth check, the table, the pictures and the
run's provenance."""

from __future__ import annotations

import html
from typing import Any

from spheremap.report.style import data_uri

__all__ = ["CSS", "figure_html", "main_page", "timing_line"]

Row = dict[str, Any]


CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; margin: 24px auto;
       max-width: 1480px; padding: 0 16px; color: #1d2125; background: #fbfbfc; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { margin-top: 1.6em; font-size: 1.25em; }
p.lead { color: #444; margin-top: 0; }
.verdict { font-size: 1.05em; padding: 10px 14px; border-left: 4px solid #2b7a4b;
           background: #eef7f1; } .verdict.bad { border-color: #b03a2e; background: #fbeeec; }
table { border-collapse: collapse; font-variant-numeric: tabular-nums; }
th, td { padding: 4px 10px; border-bottom: 1px solid #dde; text-align: right; }
th { background: #eef0f4; } td.l, th.l { text-align: left; }
.row { display: grid; grid-template-columns: repeat(3, minmax(0, 1fr)); gap: 8px;
       align-items: start; margin-bottom: 18px; }
.row figure, .pair figure { margin: 0; } .row img, .pair img { width: 100%; display: block; }
img.px { image-rendering: pixelated; }
figcaption { font-size: 0.85em; color: #444; padding: 2px 0 0; }
.pair { display: grid; grid-template-columns: repeat(3, minmax(0, 420px)); gap: 12px; }
.cbar { position: sticky; top: 0; z-index: 1; background: #fbfbfc; padding: 4px 0;
        margin-bottom: 8px; border-bottom: 1px solid #dde; }
.cbar img { display: block; width: 640px; max-width: 100%; }
.meta td, .meta th { text-align: left; }
code { background: #eef0f4; padding: 0 3px; border-radius: 3px; }
"""


def _fmt(v: float, digits: int = 4) -> str:
    return f"{v:.{digits}g}"


def timing_line(meta: dict[str, Any]) -> str:
    """The header's line of how long each part of the run took (``meta["parts_s"]``, as the
    terminal's last line says it), up to writing this page."""
    parts = meta.get("parts_s") or {}
    if not parts:
        return ""
    each = ", ".join(f"{html.escape(str(k))} {float(v):.1f} s" for k, v in parts.items())
    return (
        f"<p class='lead'>This run took {float(meta['total_wall_s']):.1f} s up to writing this "
        f"page: {each}.</p>"
    )


def main_page(
    *,
    meta: dict[str, Any],
    ref_info: dict[str, Any],
    exact_info: dict[str, Any],
    trend: dict[str, Any],
    rows: list[Row],
    images: dict[str, Any],
    extra_html: str = "",
) -> str:
    e = html.escape
    env_name = e(meta["environment"]["name"])
    env_h, env_w = meta["environment"]["shape"][:2]
    scene = meta["scene"]
    versions = meta["versions"]
    machine = meta["machine"]
    against = "Mitsuba" if ref_info["renderer"] == "mitsuba" else "the exact render"
    ref_title = "Mitsuba reference" if ref_info["renderer"] == "mitsuba" else "reference: exact"
    ok = (
        trend["vs_reference"]["monotone_decreasing"]
        and (trend["vs_reference"]["loglog_slope"] or 0) < 0
    )
    parts: list[str] = []
    add = parts.append
    add("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>")
    add("<meta name='viewport' content='width=device-width, initial-scale=1'>")
    add("<title>spheremap report: sphere map vs ray tracing</title>")
    add(f"<style>{CSS}</style></head><body>")
    add("<h1>How wrong is the sphere map? A mirror sphere, ray traced vs sphere-mapped</h1>")
    add(timing_line(meta))
    add(
        f"<p class='lead'>A perfect mirror sphere (radius {scene['radius']:g} at "
        f"{tuple(scene['center'])}) in the distant environment <b>{env_name}</b> "
        f"({env_w}x{env_h} lat-long), seen from "
        f"{tuple(scene['origin'])} looking at {tuple(scene['target'])}, up {tuple(scene['up'])}, "
        f"fov {scene['fov']:g} deg, {scene['width']}x{scene['height']} pixels, one ray per pixel "
        f"centre. The sphere map is resampled from the panorama for this very view "
        f"({meta['config']['samples']}x{meta['config']['samples']} samples per texel, box filter) "
        f"and looked up per pixel (bilinear), so the error measured is the map's own: "
        f"parametrization and resampling.</p>"
    )
    if ref_info["renderer"] != "mitsuba":
        add(
            "<p class='verdict bad'><b>No Mitsuba ground truth in this report:</b> the "
            "reference is the Rust core's exact render (<code>--reference exact</code>).</p>"
        )
    add(
        f"<p class='verdict{'' if ok else ' bad'}'>{e(trend['sentence'])}<br>"
        f"{e(trend['sentence_vs_exact'])}</p>"
    )

    # Ground-truth check.
    add("<h2>Reference and ground-truth check</h2>")
    if ref_info["renderer"] == "mitsuba":
        c = exact_info["check"]
        add(
            f"<p>Mitsuba {e(str(versions['mitsuba']))} (<code>{e(ref_info['variant'])}</code>) "
            f"rendered the reference in {ref_info['render_s']:.2f} s (the first render in this "
            "process: Dr.Jit's tracing and JIT, or its kernel cache, included; scene build "
            f"{ref_info['build_s']:.2f} s). The Rust core's exact render "
            f"takes {exact_info['render_s'] * 1e3:.1f} ms (median of {meta['config']['repeats']}). "
            f"<b>Exact vs Mitsuba</b> on the {c['interior_px']} interior object pixels (3x3 "
            f"neighbourhood inside both masks): max |difference| "
            f"<b>{c['interior_max_abs']:.3g}</b> (mean {c['interior_mean_abs']:.2g}; the "
            f"reference's brightest interior value is {c['interior_ref_max']:.3g}); "
            f"{c['silhouette_px_excluded']} silhouette pixels excluded; the hit masks differ on "
            f"{c['mask_mismatch_px']} pixels; background max |difference| "
            f"{c['background_max_abs']:.3g}. "
            + (
                f"That is within the float32 tolerance ({c['tolerance']:.3g}), so the "
                "differences below are the sphere map's, not Mitsuba's.</p>"
                if c["agrees"]
                else f"</p><p class='verdict bad'><b>The exact render DISAGREES with Mitsuba</b> "
                f"beyond the float32 tolerance ({c['tolerance']:.3g}): the numbers below mix "
                "a core or reference bug into the sphere-map error.</p>"
            )
        )
    add("<div class='pair'>")
    add(figure_html(images["reference"], f"{ref_title} ({scene['width']}x{scene['height']})"))
    add(figure_html(images["exact"], "Rust core, exact lookups"))
    add(
        figure_html(
            images["map"],
            f"the sphere map itself, {meta['sphere_map_shown']}x"
            f"{meta['sphere_map_shown']}, row 0 at the top (a mirror ball seen from far away; "
            "the rim is the direction behind the sphere, and texels outside the disk hold "
            "that direction's colour)",
            pixelated=True,
        )
    )
    add("</div>")
    add(
        f"<p>Previews: linear radiance x 2^{meta['exposure']:g} (one exposure for every image "
        "on this page), clamped, sRGB.</p>"
    )

    # Table.
    add("<h2>Error and time per map size</h2>")
    add(
        f"<p>Errors on the object's {ref_info['object_px']} pixels against {e(against)}, in "
        "linear radiance (the panorama's own units); relMSE = mean((x-y)^2/(y^2+0.01)). "
        "'vs exact' is the object RMSE against the Rust exact render. Times are medians of "
        f"{meta['config']['repeats']} runs on {machine['cpu_count']} CPUs.</p>"
    )
    add(
        "<table><tr><th>map size</th><th>RMSE</th><th>relMSE</th><th>mean |err|</th>"
        "<th>max |err|</th><th>p99 |err|</th><th>RMSE vs exact</th><th>frame RMSE</th>"
        "<th>map build</th><th>render</th></tr>"
    )
    for r in rows:
        add(
            f"<tr><td>{r['size']}</td><td>{_fmt(r['object_rmse'])}</td>"
            f"<td>{_fmt(r['object_relmse'])}</td><td>{_fmt(r['object_mean_abs'])}</td>"
            f"<td>{_fmt(r['object_max_abs'])}</td><td>{_fmt(r['object_p99_abs'])}</td>"
            f"<td>{_fmt(r['vs_exact_object_rmse'])}</td><td>{_fmt(r['frame_rmse'])}</td>"
            f"<td>{r['map_build_s'] * 1e3:.1f} ms</td><td>{r['render_s'] * 1e3:.1f} ms</td></tr>"
        )
    add(
        "<tr><td class='l'>exact lookups</td><td colspan='7' class='l'>no map: the core's "
        "exact render (for the speed comparison)</td><td>-</td>"
        f"<td>{exact_info['render_s'] * 1e3:.1f} ms</td></tr>"
    )
    if ref_info["renderer"] == "mitsuba":
        add(
            f"<tr><td class='l'>Mitsuba</td><td colspan='7' class='l'>the reference, "
            f"{e(str(ref_info['variant']))}, one render (the first in the process; scene "
            f"build {ref_info['build_s'] * 1e3:.1f} ms)</td><td>-</td>"
            f"<td>{ref_info['render_s'] * 1e3:.1f} ms</td></tr>"
        )
    add("</table>")
    add(
        f"<p><img src='{data_uri(images['trend'])}' alt='error vs map size' "
        "style='max-width:720px;width:100%'></p>"
    )

    # Per-size images.
    hm = meta["heatmap"]
    add("<h2>Per size: reference | sphere map | error</h2>")
    add(
        f"<p>Heatmap: |sphere map - {e(against)}| per pixel (mean over RGB), on one log scale "
        f"for all sizes, {hm['vmin']:.3g} to {hm['vmax']:.3g} (clipped at both ends); off-object "
        "pixels in grey.</p>"
    )
    add("<div class='sizes'>")
    add(f"<div class='cbar'><img src='{data_uri(images['colorbar'])}' alt='colour scale'></div>")
    for r in rows:
        s = r["size"]
        add("<div class='row'>")
        add(figure_html(images["reference"], ref_title))
        add(
            figure_html(
                images["approx"][s],
                f"sphere map {s}x{s}: RMSE {_fmt(r['object_rmse'])}, "
                f"max {_fmt(r['object_max_abs'])}",
            )
        )
        add(figure_html(images["heat"][s], f"|error|, size {s}", pixelated=True))
        add("</div>")
    add("</div>")

    add(extra_html)

    # Provenance.
    llvm = f"libLLVM {ref_info['llvm_version']}" if ref_info.get("llvm_version") else ""
    add("<h2>Run</h2><table class='meta'>")
    rows_meta = [
        ("date", meta["date"]),
        ("versions", ", ".join(f"{k} {v}" for k, v in versions.items() if v)),
        (
            "reference",
            f"{ref_info['renderer']} {ref_info.get('variant') or ''} {llvm}",
        ),
        ("machine", f"{machine['platform']}; {machine['cpu']}; {machine['cpu_count']} CPUs"),
        (
            "environment",
            f"{meta['environment']['name']} ({meta['environment']['path']}), "
            f"{meta['environment']['clamped_negatives']} negative values clamped",
        ),
        (
            "settings",
            f"sizes {meta['config']['sizes']}, {meta['config']['samples']}x"
            f"{meta['config']['samples']} samples per texel, {meta['config']['repeats']} "
            "repeats",
        ),
        (
            "total wall time",
            f"{meta['total_wall_s']:.1f} s (the whole run, up to writing this page)",
        ),
    ]
    for k, v in rows_meta:
        add(f"<tr><th>{e(k)}</th><td>{e(str(v))}</td></tr>")
    add("</table></body></html>\n")
    return "\n".join(parts)


def figure_html(png: bytes, caption: str, pixelated: bool = False) -> str:
    cls = " class='px'" if pixelated else ""
    cap = html.escape(caption)
    img = f"<img{cls} src='{data_uri(png)}' alt='{cap}'>"
    return f"<figure>{img}<figcaption>{cap}</figcaption></figure>"
