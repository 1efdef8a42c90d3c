"""``spmctl analyze``: a real (or twin-made) motion-capture recording against its reference."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from spmctl.cli.app import app
from spmctl.cli.common import fail, output_folder


_VERTICAL_NOTE = {
    "lab": "Base frame's vertical: the lab's +Z (VICON's floor calibration); the markers lie "
           "{layout_off_plane_mm:.2f} mm RMS from their best plane.",
    "markers": "Base frame's vertical: the normal of the marker plane (the markers lie "
               "{layout_off_plane_mm:.2f} mm RMS from it).",
}


@app.command("analyze")
def analyze(
    reference: str = typer.Option(..., "--reference",
                                  help="Host run folder, trajectory CSV or trial name (YPRT)."),
    mocap: Path = typer.Option(..., "--mocap",
                               help="VICON Nexus CSV export (Trajectories) or a CSV of time and "
                                    "quaternion / yaw-pitch-roll."),
    out: Path | None = typer.Option(None, "--out", help="Folder for tables, figures and "
                                                        "report.md (default: "
                                                        "./analysis_<mocap file name>)."),
    seed_alignment: bool = typer.Option(False, "--seed-alignment",
                                        help="Also report the seed's alignment (one lag from "
                                             "the yaw cross-correlation, no rate)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    subject: str | None = typer.Option(None, "--subject",
                                       help="VICON subject, when the file holds several."),
    center_marker: str = typer.Option("Center", "--center-marker",
                                      help="Marker at the platform's centre (yaw zero)."),
    y_marker: str = typer.Option("+Y", "--y-marker",
                                 help="Marker on the platform's +y axis (yaw zero)."),
    layout: str = typer.Option("median", "--layout",
                               help="Reference marker layout: 'median' or 'first' (frame)."),
    vertical: str = typer.Option("lab", "--vertical",
                                 help="Base frame's vertical: 'lab' (the lab's +Z, VICON's "
                                      "floor calibration) or 'markers' (normal of the marker "
                                      "plane; only for a planar layout)."),
    planar_tol_mm: float = typer.Option(0.3, "--planar-tol-mm",
                                        help="With --vertical markers: largest RMS distance "
                                             "of the markers from their plane (mm)."),
    fit_rate: bool = typer.Option(True, "--fit-rate/--no-fit-rate",
                                  help="Estimate the clock-rate ratio (default) or the offset "
                                       "only."),
    max_gap_s: float = typer.Option(0.1, "--max-gap", help="Reference samples in longer gaps "
                                                           "of the recording are left out (s)."),
) -> None:
    """Align a motion-capture recording with its reference (offset and clock rate), then write
    the seed's tables (max/mean |error|, percentiles), figures and a markdown report."""
    from spmctl.analysis.align import align_seed, align_time, compare
    from spmctl.analysis.markers import VERTICALS, orientation_from_markers
    from spmctl.analysis.mocap import is_vicon_csv, read_orientation_csv, read_vicon_csv
    from spmctl.analysis.report import write_report
    from spmctl.runfolder import load_reference
    from spmctl.errors import SpmError

    if layout not in ("median", "first"):
        raise typer.BadParameter(f"{layout!r} is not 'median' or 'first'", param_hint="--layout")
    if vertical not in VERTICALS:
        raise typer.BadParameter(f"{vertical!r} is not 'lab' or 'markers'",
                                 param_hint="--vertical")
    if not planar_tol_mm > 0:
        raise typer.BadParameter(f"{planar_tol_mm} must be a positive length (mm)",
                                 param_hint="--planar-tol-mm")
    if not max_gap_s > 0:
        raise typer.BadParameter(f"{max_gap_s} must be a positive time (s)",
                                 param_hint="--max-gap")
    if not mocap.is_file():
        raise typer.BadParameter(f"{mocap} is not a file", param_hint="--mocap")
    out = out if out is not None else Path.cwd() / f"analysis_{mocap.stem}"
    with output_folder(out):
        try:
            ref = load_reference(reference)
            if is_vicon_csv(mocap):
                markers = read_vicon_csv(mocap, subject)
                measured = orientation_from_markers(
                    markers, center=center_marker, plus_y=y_marker, reference=layout,
                    vertical=vertical, planar_tol_m=planar_tol_mm * 1e-3)
                source = {"format": "vicon", "subject": markers.subject, "vertical": vertical,
                          "layout_off_plane_mm": measured.layout_off_plane_m * 1e3,
                          "markers": list(markers.names), "rate_hz": markers.rate_hz,
                          "frames": len(markers), "frames_used": len(measured),
                          "frames_dropped": int(len(measured.dropped)),
                          "reference_frame": measured.reference_frame}
            else:
                if subject is not None:
                    raise typer.BadParameter("--subject applies to VICON exports only",
                                             param_hint="--subject")
                measured = read_orientation_csv(mocap)
                source = {"format": "orientation", "samples": len(measured),
                          "rows_dropped": int(len(measured.dropped))}
            al = align_time(ref, measured, fit_rate=fit_rate, max_gap_s=max_gap_s)
            comps = [compare(ref, measured, al, label=ref.name, max_gap_s=max_gap_s)]
            summary = {
                "trial": ref.name,
                "reference": str(reference),
                "mocap": str(mocap),
                "source": source,
                "alignment": al.to_dict(),
                "error_rad": comps[0].summary,
                "samples": int(len(comps[0].t_ref)),
                "reference_samples": int(len(ref)),
                "out": str(out),
            }
            if seed_alignment:
                sa = align_seed(ref, measured)
                comps.append(compare(ref, measured, sa, label=f"{ref.name} (seed alignment)",
                                     max_gap_s=max_gap_s))
                summary["seed_alignment"] = {"alignment": sa.to_dict(),
                                             "error_rad": comps[1].summary,
                                             "samples": int(len(comps[1].t_ref))}
            notes = [f"Reference `{reference}` ({ref.name}, {len(ref)} samples, "
                     f"{ref.duration:.2f} s) against `{mocap}` ({source['format']})."]
            if "vertical" in source:
                notes.append(_VERTICAL_NOTE[vertical].format(**source))
            report = write_report(out, comps, title=f"{ref.name}: reference vs motion capture",
                                  notes=notes, summary=summary)
        except (SpmError, ValueError, OSError) as exc:
            if isinstance(exc, typer.BadParameter):
                raise
            fail(str(exc))
    if as_json:
        typer.echo(json.dumps(summary))
        return
    from rich.console import Console
    from rich.table import Table

    con = Console()
    for c in comps:
        a = c.alignment
        table = Table(title=f"{c.label}: |measured - reference| (rad), {len(c.t_ref)} of "
                            f"{c.n_reference} samples")
        table.add_column("axis")
        for col in ("max", "mean", "p5", "p95"):
            table.add_column(col, justify="right")
        for axis, st in c.summary.items():
            table.add_row(axis, *(f"{st[k]:.4f}" for k in ("max", "mean", "p5", "p95")))
        con.print(table)
        con.print(f"alignment {a.method}: offset {a.offset_s:.6f} s, rate {a.rate:.8f} "
                  f"({a.rate_ppm:+.1f} ppm)")
    if "vertical" in source:
        con.print(notes[-1])
    con.print(f"report: {report}")
