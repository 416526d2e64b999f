"""`pmsm-bench campaign CAMPAIGN.toml`: a base scenario run over grids and Monte Carlo samples (docs/campaigns.md).

Every cell's scenario is validated before any runs (a bad axis key exits 2 naming it).  Cells run
offline (SIL) or, with --lockstep, over the embedded virtual bus; on a local process pool
(--workers, default all cores) or Dask (--dask-local N starts a cluster on 127.0.0.1 over TLS with a
temporary certificate, --scheduler tcp://HOST:PORT joins one, tls://HOST:PORT with --tls-ca-file,
--tls-cert, --tls-key or --dask-config YAML).  Results go to --out: rows.jsonl (a row per finished
cell, as it finishes), results.parquet, results.csv, report.md, summary.json, heat-map PNGs and,
with --record-worst N, Rerun recordings of the N worst cells under worst/.  --set KEY=VALUE is a key
of every cell, applied after the campaign's [set] (e.g. the tuned gains of a `tune` study's best.toml).

Exit status: 0 every cell has a row (cells that fail or trip are results, not errors); 1 some
cells could not run (status "error"); 2 bad input, nothing ran; 130 interrupted (the rows so far
are kept: re-run with --resume).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from hil.commands import options
from hil.errors import ConfigError


def add_engine_arguments(p: argparse.ArgumentParser) -> None:
    """--workers N | --dask-local N | --scheduler tcp://HOST:PORT (tls:// with --tls-ca-file, --tls-cert,
    --tls-key or --dask-config): where the cells run (`campaign`, `tune`)."""
    engine = p.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, metavar="N", help="local process pool size (default: all cores)")
    engine.add_argument("--dask-local", type=int, metavar="N", help="run on a Dask LocalCluster of N worker processes "
                                                                    "bound to 127.0.0.1")
    engine.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on a running Dask cluster (its workers "
                                                                        "must have this package installed); tls://HOST:PORT "
                                                                        "with the TLS options below")
    tls = p.add_argument_group("TLS for a tls:// --scheduler (docs/campaigns.md)")
    tls.add_argument("--tls-ca-file", metavar="PEM", help="the CA certificate the cluster's certificates are signed by")
    tls.add_argument("--tls-cert", metavar="PEM", help="this client's certificate, signed by that CA")
    tls.add_argument("--tls-key", metavar="PEM", help="the certificate's private key (default: in --tls-cert's file)")
    tls.add_argument("--dask-config", metavar="YAML", help="a Dask configuration file with distributed.comm.tls "
                                                           "(ca-file, client.cert, client.key) instead of the three above")


def add_campaign_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("campaign", help="campaign TOML file, e.g. campaigns/quick.toml")
    p.add_argument("--out", metavar="DIR", help="directory for rows.jsonl, results.parquet/.csv, report.md, heat-maps "
                                               "(default runs/campaign-<name>-<time>)")
    add_engine_arguments(p)
    p.add_argument("--lockstep", action="store_true", help="run each cell in lockstep over the embedded virtual bus "
                                                            "instead of offline")
    p.add_argument("--resume", action="store_true", help="continue the campaign in --out: skip the cells with a row")
    p.add_argument("--record-worst", type=int, default=0, metavar="N",
                   help="re-run the N worst cells with a Rerun recording each (under <out>/worst/)")
    p.add_argument("--dry-run", action="store_true", help="validate and list the cells, run nothing")
    options.add_set(p)
    options.add_no_progress(p)


def engine_of(args: argparse.Namespace):
    """The engine the options of add_engine_arguments ask for (ConfigError naming a bad one)."""
    from hil.campaign.engines import TLS_OPTIONS, DaskEngine, ProcessPool, default_workers, scheduler_security

    tls_given = [option for option in TLS_OPTIONS if getattr(args, option[2:].replace("-", "_")) is not None]
    if tls_given and not args.scheduler:
        raise ConfigError(tls_given[0], "gives the credentials of a tls:// --scheduler, and none was given",
                          "add --scheduler tls://HOST:PORT (--dask-local makes its own temporary certificate)")
    if args.scheduler:
        if not args.scheduler.startswith(("tcp://", "tls://")):
            raise ConfigError("--scheduler", f"{args.scheduler!r} is not a scheduler address", "e.g. tcp://127.0.0.1:8786")
        security = scheduler_security(args.scheduler, args.tls_ca_file, args.tls_cert, args.tls_key, args.dask_config)
        return DaskEngine(scheduler=args.scheduler, security=security)
    if args.dask_local is not None:
        if args.dask_local < 1:
            raise ConfigError("--dask-local", f"needs at least 1 worker, got {args.dask_local}")
        return DaskEngine(local_workers=args.dask_local)
    workers = default_workers() if args.workers is None else args.workers
    if workers < 1:
        raise ConfigError("--workers", f"needs at least 1 worker, got {workers}")
    return ProcessPool(workers)


def run_campaign(args: argparse.Namespace) -> int:
    from hil.campaign.cell import METRICS
    from hil.campaign.cells import plan_campaign
    from hil.campaign.report import rerun_command
    from hil.campaign.run import execute_campaign
    from hil.campaign.spec import load_campaign
    from hil.campaign.store import check_out_dir

    if args.record_worst < 0:
        raise ConfigError("--record-worst", f"must be ≥ 0, got {args.record_worst}")
    if args.resume and not args.out:
        raise ConfigError("--resume", "continues the campaign in a folder, and none was given",
                          "add --out DIR, the folder of the interrupted campaign (its last lines name it)")
    campaign = load_campaign(args.campaign, METRICS).with_set(options.overrides(args))
    plan = plan_campaign(campaign, lockstep=args.lockstep)
    if args.dry_run:
        for cell in plan.cells:
            print(f"{cell.index:5d} {cell.cell_id} [{'+'.join(cell.groups)}]  {rerun_command(plan, cell)}")
        print(f"{len(plan.cells)} cells ({plan.duplicates} duplicates merged)", file=sys.stderr)
        return 0
    out = Path(args.out) if args.out else Path("runs") / f"campaign-{Path(args.campaign).stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    check_out_dir(out, args.resume)
    engine = engine_of(args)
    try:
        print(f"campaign: {len(plan.cells)} cells on {engine.label} -> {out}", file=sys.stderr)
        run = execute_campaign(plan, engine, out, resume=args.resume, progress=not args.no_progress,
                           record_worst=args.record_worst)
    finally:
        engine.close()
    print(run.report)
    print(f"rows: {run.files['parquet']}  {run.files['csv']}  report: {run.files['report']}")
    if run.interrupted:
        print(f"campaign: interrupted after {run.ran} cells; {len(run.rows)} of {len(plan.cells)} rows kept. "
              f"Continue with: pmsm-bench campaign {args.campaign} --out {out} --resume", file=sys.stderr)
        return 130
    return 1 if any(r["status"] == "error" for r in run.rows) else 0
