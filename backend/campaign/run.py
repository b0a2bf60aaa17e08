"""`qball campaign`: expand the campaign file, fly what is not done yet on the cluster, gather, draw."""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from backend.campaign.engine import CONNECT_TIMEOUT_S, dask_client, run_tasks
from backend.campaign.flights import flight_spec, run_flights
from backend.campaign.spec import expand, load_campaign
from backend.campaign.results import ResultStore
from sim.config import ConfigError

TASKS_PER_WORKER = 4       # fly-only chunks: enough tasks that every worker stays busy to the end


def check_flights(flights: list[dict], source: str | Path) -> None:
    """Build every flight's configs before anything flies: a bad value is refused with its field named."""
    for f in flights:
        try:
            flight_spec(f)
        except ConfigError as e:
            raise ConfigError(f"{source}: {str(e).splitlines()[0]}") from None


def batches(flights: list[dict], action: str, chunk: int, workers: int) -> list[list[dict]]:
    """One flight per task to diagnose; fly-only flights in fleets of one mission, vehicle and length."""
    if action == "fly_and_diagnose":
        return [[f] for f in flights]
    fleets: dict[tuple, list[dict]] = {}
    for f in flights:
        fleets.setdefault((f["mission"], f["vehicle"], f.get("duration_s")), []).append(f)
    size = max(1, min(chunk, math.ceil(len(flights) / (TASKS_PER_WORKER * max(workers, 1)))))
    return [fleet[i:i + size] for fleet in fleets.values() for i in range(0, len(fleet), size)]


def run_campaign(path: str | Path, out: str | Path, scheduler: str | None = None, workers: int | None = None,
                 quiet: bool = False, figures: bool = True, connect_timeout_s: float = CONNECT_TIMEOUT_S) -> dict:
    """Fly the campaign's missing flights, write DIR/results.parquet and the figures; return a summary."""
    t0 = time.perf_counter()
    campaign = load_campaign(path)
    flights = expand(campaign)
    check_flights(flights, path)
    if not quiet:
        from backend.firstrun import notice_if_compiling

        notice_if_compiling("qball campaign")      # the workers compile (once, cached next to the sources)
    store = ResultStore(out)
    done = store.done_ids()
    todo = [f for f in flights if f["flight_id"] not in done]
    failed = []
    if todo:
        with dask_client(scheduler, workers, connect_timeout_s) as client:
            n_workers = len(client.scheduler_info().get("workers", {})) or 1
            if not quiet:
                where = scheduler or f"a local cluster of {n_workers} worker(s)"
                if client.dashboard_link:
                    where += f" (dashboard {client.dashboard_link})"
                print(f"campaign {campaign.name}: {len(flights)} flights, {len(flights) - len(todo)} done before, "
                      f"flying {len(todo)} on {where}", file=sys.stderr, flush=True)
            failed = run_tasks(client, run_flights, batches(todo, campaign.action, campaign.chunk_flights, n_workers),
                               (campaign.action,), store.write, len(todo), campaign.name, quiet)
    table, others = store.gather([f["flight_id"] for f in flights])
    table = store.with_inputs(table, flights)
    store.save(table)
    written = []
    if figures and table.num_rows:
        from backend.campaign.figures import summary_figures

        written = summary_figures(table, Path(out), campaign.action)
    errors = table.column("error").drop_null().to_pylist() if "error" in table.column_names else []
    return {"campaign": campaign.name, "out": str(out), "table": str(store.table_path), "flights": len(flights),
            "flown": len(todo) - sum(len(b) for b, _ in failed), "done_before": len(flights) - len(todo),
            "failed_on_cluster": [{"flights": len(b), "reason": why} for b, why in failed],
            "flight_errors": len(errors), "rows_of_other_flights_in_parts": others,
            "figures": [p.name for p in written], "wall_s": round(time.perf_counter() - t0, 1)}
