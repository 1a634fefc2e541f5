"""`mango report`: run folders and run_goals.py outputs -> Table 7 / Table 8 tables (markdown, CSV) and plots."""

HELP = "aggregate run folders and run_goals.py outputs into Table 7 / Table 8 shaped tables and plots"


def add_arguments(parser):
    parser.add_argument("runs", nargs="+", metavar="RUN",
                        help="run folders (`mango train --out`, evaluated by eval/run_goals.py) or run_goals.py JSON files")
    parser.add_argument("--out", default="runs/report", help="folder for report.md, table7.csv, table8.csv and PNGs")


def run(args):
    from eval.report import build_report

    text, files = build_report(args.runs, args.out)
    print(text)
    print("wrote " + ", ".join(str(f) for f in files))
    return 0
