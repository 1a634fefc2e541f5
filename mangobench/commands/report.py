"""`mango report`: run folders, sweep folders and run_goals.py outputs -> Table 7 / Table 8 tables with seed
statistics (markdown, CSV) and plots."""

from pathlib import Path

HELP = ("aggregate run folders, sweep folders and run_goals.py outputs into Table 7 / Table 8 shaped tables with "
        "bootstrap CIs of the mean and IQM over seeds, and plots")


def add_arguments(parser):
    parser.add_argument("runs", nargs="+", metavar="RUN",
                        help="run folders (`mango train --out`, evaluated by eval/run_goals.py), sweep folders "
                             "(`mango sweep`: their finished cells) or run_goals.py JSON files")
    parser.add_argument("--out", default=None,
                        help="folder for report.md, table7.csv, table8.csv, stats.csv and PNGs (default: SWEEP/report "
                             "for one sweep folder, else runs/report)")
    parser.add_argument("--any-code", action="store_true",
                        help="average runs of different code versions too (by default they are groups of their own); "
                             "for runs across commits that change no training or evaluation")


def run(args):
    from mango_core.io import check_folder_path
    from mangobench.report import build_report, is_sweep

    if args.out is not None and not args.out.strip():
        raise ValueError("--out is empty; give a folder, or leave --out out for the default")
    out = args.out or (Path(args.runs[0]) / "report" if len(args.runs) == 1 and is_sweep(args.runs[0]) else "runs/report")
    check_folder_path(out, "--out")  # before the runs are read: nothing is made for a report that cannot be written
    text, files = build_report(args.runs, out, any_code=args.any_code)
    print(text)
    print("wrote " + ", ".join(str(f) for f in files))
    return 0
