"""``skelfuse calibrate``."""

from __future__ import annotations

import argparse

from .common import EXIT_OK, check_output, read_options, report_stream


def run(args: argparse.Namespace) -> int:
    from ..calibrate.quality import format_report
    from ..calibrate.session import calibrate_files
    from ..io.calibration import write_calibration

    check_output(args.output, args.inputs, ".json", "calibrate writes a calibration JSON")
    calibration = calibrate_files(args.inputs, args.reference,
                                  time_offsets=not args.no_time_offsets, by_stem=args.takes,
                                  seconds=args.sample, **read_options(args))
    write_calibration(calibration, args.output)
    quality = calibration.extra["quality"]
    takes = calibration.extra.get("takes")
    offsets = ({name: cam.time_offset for name, cam in calibration.cameras.items()}
               if not takes or calibration.extra.get("windows") else None)
    out = report_stream(args.output)
    count = f", {len(takes)} takes" if takes and not calibration.extra.get("windows") else ""
    window = calibration.extra.get("windows")
    sample = (f", on {window['seconds']:.0f} s in {window['count']} windows of the "
              f"{window['duration']:.0f} s recording" if window else "")
    print(f"calibrated {len(calibration.cameras)} cameras from the skeletons{count}{sample} in "
          f"{calibration.extra['seconds']:.1f} s (reference {calibration.extra['reference']}; "
          f"floor from the {calibration.extra['floor_method']}); residuals:", file=out)
    print(format_report(quality, offsets), file=out)
    print(f"wrote {args.output}", file=out)
    return EXIT_OK

