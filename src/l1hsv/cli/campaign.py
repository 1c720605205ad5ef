"""``l1hsv campaign FILE``: a Monte Carlo campaign (docs/campaigns.md)."""

from __future__ import annotations

from l1hsv.cli import _common

#: run_campaign's and Campaign's keywords that are options of this command, by option.
OPTIONS = {"only": "--only", "out_dir": "--out", "runs": "--runs"}


def _as_option(exc):
    """A :class:`~l1hsv.errors.ParameterError` of the Python API naming its option instead
    of its keyword (``out_dir`` -> ``--out``); any other as it is."""
    from l1hsv.errors import ParameterError

    if exc.field not in OPTIONS:
        return exc
    return ParameterError(OPTIONS[exc.field], exc.message)


def add_parser(sub):
    p = sub.add_parser("campaign", help="a Monte Carlo campaign: many runs with dispersed "
                                        "parameters, a Parquet table and a report")
    p.add_argument("file", metavar="CAMPAIGN_TOML", help="the campaign file")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default ./campaign-<name>)")
    p.add_argument("--runs", type=int, default=None, metavar="N",
                   help="parameter draws (overrides the file's: a quick look at a big study)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="processes (default: the machine's cores; 1 runs in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on a Dask cluster: 'local' (a LocalCluster of --workers processes) "
                        "or the scheduler's tcp://HOST:PORT (its workers need l1hsv)")
    p.add_argument("--resume", action="store_true",
                   help="complete the table in --out: run only what is missing")
    p.add_argument("--only", default=None, metavar="I[,J...]",
                   help="run only these draws (e.g. to look at one again, into another --out); "
                        "adds those not yet in the table")
    p.add_argument("--no-figures", action="store_true", help="no figures in the report")
    _common.add_json(p, "one JSON object and no progress bar")
    p.set_defaults(run=run)


def _only(text):
    from l1hsv.errors import ParameterError

    if text is None:
        return None
    try:
        out = [int(v) for v in text.split(",")]      # an empty item is a typo: refused
    except ValueError:
        raise ParameterError("--only", f"must be draw numbers separated by commas, got "
                                       f"{text!r}") from None
    if not out:
        raise ParameterError("--only", "names no draw")
    return out


def run(args) -> int:
    from pathlib import Path

    from l1hsv.errors import ParameterError
    from l1hsv.studies import delay_margin_table, load_campaign, run_campaign, write_report

    _common.announce_compiles()    # before the worker processes start: they inherit it
    camp = load_campaign(args.file)
    if args.runs is not None:
        try:
            camp = camp.with_runs(args.runs)
        except ParameterError as exc:
            raise _as_option(exc) from None
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise ParameterError("--workers", f"must be in 1..1024, got {args.workers}")
    only = _only(args.only)
    out = (Path(f"campaign-{camp.name}") if args.out is None
           else _common.out_folder(args.out))
    bar = None

    def progress(done, total, failed):
        nonlocal bar
        if bar is None and not args.json:        # from the first row: an error prints alone
            from tqdm import tqdm

            bar = tqdm(total=total, unit="run", desc=camp.name, dynamic_ncols=True)
        if bar is not None:
            bar.total = total
            bar.set_postfix(failed=failed, refresh=False)
            bar.update(done - bar.n)

    try:
        if only is not None:
            for i in only:
                camp.draw(i)                 # checks the range, names the draw
        table = run_campaign(camp, out, workers=args.workers, resume=args.resume, only=only,
                             progress=progress, scheduler=args.scheduler)
    except ParameterError as exc:            # the option's name, not the keyword's
        raise _as_option(exc) from None
    finally:
        if bar is not None:
            bar.close()
    df = table.read()
    dm = delay_margin_table(out) if camp.delay_margin is not None else None
    try:
        report = write_report(camp, df, out, figures=not args.no_figures, dm=dm)
    except ParameterError as exc:            # a report that cannot be written names --out
        raise _as_option(exc) from None
    ok = int(df["status"].isin(["ok", "stiff"]).sum())
    # a delay-margin study alone has no Monte Carlo table (it had named a folder never made)
    mc_table = str(table.folder) if camp.runs else None
    result = {"runs": len(df), "ok": ok, "failed": int(len(df) - ok),
              "table": mc_table, "report": str(report)}
    if dm is not None:
        result["delay_margin"] = {"table": str(out / "delay_margin"), "points": len(dm),
                                  "margins_s": [
                                      {"controller": r["controller"],
                                       "gamma": None if r["gamma"] != r["gamma"]
                                       else float(r["gamma"]),
                                       "margin_s": float(r["margin_s"]),
                                       # [passes, fails]: fails null when even the largest
                                       # delay searched passed (the margin is at least that)
                                       "bracket_s": [float(r["bracket_lo_s"]),
                                                     float(r["bracket_hi_s"])],
                                       # why a run of the search could not be flown ("")
                                       "message": (r["message"] if isinstance(
                                           r.get("message"), str) else "")}
                                      for _, r in (dm.sort_values(["controller", "gamma"])
                                                   if len(dm) else dm).iterrows()]}
    if args.json:
        _common.print_json(result)
    else:
        where = f"table {mc_table}, " if mc_table else ""
        print(f"{result['runs']} runs, {ok} ok, {result['failed']} failed; {where}report "
              f"{result['report']}")
        if dm is not None:
            print(f"delay margin: {len(dm)} points, table {out / 'delay_margin'}")
    return 0
