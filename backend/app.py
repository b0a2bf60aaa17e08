"""The FastAPI application: routers, the console's static files, errors as clear JSON."""
from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from backend.api import console, docs, fleet, missions, params, recordings, system, telemetry, vehicle
from backend.api.deps import VEHICLE, VEHICLE_RESPONSES, StateDep
from backend.guard import Guard
from backend.lanes import ClientGone
from backend.errors import LoopUnavailable
from backend.state import ServerState
from sim.config import ConfigError

FRONTEND = Path(__file__).resolve().parent.parent / "frontend"


def create_app(state: ServerState) -> FastAPI:
    app = FastAPI(title="Qball-X4 ground control station",
                  description="Missions, vehicle commands, live parameters, recordings and telemetry for the "
                              "Quanser Qball-X4 (embedded simulator or the real vehicle over QuaRC).",
                  version="0.1.0", docs_url=None, redoc_url=None,
                  responses={400: {"description": "a foreign Host header, or a body that cannot be parsed"}})
    docs.install(app)
    app.state.qball = state
    app.add_middleware(Guard, settings=state.settings)
    # the console's routes first: /api/missions/{name}/plan must not be taken by /api/missions/{name:path}
    for r in (console.router, system.router, vehicle.safety_router, vehicle.router, missions.router,
              missions.kinds_router, params.router,
              recordings.router, telemetry.router, fleet.router):
        app.include_router(r)
    for name in ("planning", "dop", "diagnosis", "tuning"):
        try:
            mod = __import__(f"backend.api.{name}", fromlist=["router"])
        except ImportError:
            continue   # that analysis is not installed in this build
        app.include_router(mod.router)

    @app.get("/api/history", tags=["telemetry"], dependencies=[VEHICLE], responses=VEHICLE_RESPONSES)
    def history(st: StateDep,seconds: float = Query(20.0, gt=0, le=30)):
        """Recent telemetry (50 Hz) for charts."""
        return telemetry.history_json(st.session, seconds)

    @app.get("/api/config", tags=["system"])
    def client_config(request: Request, st: StateDep):
        """What the console needs to know: the 3D view's port (the one it really runs on), the flyable zone, ...,
        and each vehicle's motors from its vehicle file (`motors`: airframe, command unit, each rotor's telemetry
        column and label, in the file's rotor order)."""
        from sim.flight import rotor_labels
        return {"viser_port": st.view.port if st.view else None, "flyable_zone": st.settings.flyable_zone.model_dump(),
                "telemetry_rate_hz": st.settings.telemetry_rate_hz, "vehicle": st.session.kind,
                "vehicles": list(st.sessions),
                "motors": {name: {"airframe": c.vehicle.name, "unit": c.vehicle.command_unit,
                                  "rotors": rotor_labels(c.vehicle)} for name, c in st.sims.items()}}

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            # Starlette names only the first route that matched the path; the path has them all
            methods = set()
            for route in app.router.routes:
                match, _ = route.matches({**request.scope, "method": "\x00"})
                if match != Match.NONE and getattr(route, "methods", None):
                    methods |= set(route.methods)
            headers["Allow"] = ", ".join(sorted(methods))
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def invalid_request(_request, exc: RequestValidationError):
        from backend.store import check_name
        errors = []
        for raw in exc.errors():
            e = {k: raw[k] for k in ("loc", "msg", "type") if k in raw}
            if e.get("type") == "string_pattern_mismatch" and list(e["loc"])[-1:] == ["name"]:
                try:
                    check_name(str(raw.get("input", "")), "name")
                except ValueError as why:
                    e["msg"] = str(why)       # the rule in words, not the regular expression
            errors.append(e)
        return JSONResponse({"detail": errors}, status_code=422)

    @app.exception_handler(ClientGone)
    async def client_gone(_request, _exc: ClientGone):
        return Response(status_code=499)      # nobody reads it: the client closed its connection

    @app.exception_handler(LoopUnavailable)
    async def loop_unavailable(_request, exc: LoopUnavailable):
        return JSONResponse({"detail": str(exc)}, status_code=503, headers={"Retry-After": "1"})

    @app.exception_handler(ConfigError)
    async def config_error(_request, exc: ConfigError):
        return JSONResponse({"detail": str(exc)}, status_code=422)

    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(FRONTEND / "index.html")

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon():
        return FileResponse(FRONTEND / "favicon.svg", media_type="image/svg+xml")

    app.mount("/static", StaticFiles(directory=FRONTEND), name="static")
    return app
