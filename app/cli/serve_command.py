"""``mmlab serve``: the REST API and the browser console, after the simulator is compiled."""

from __future__ import annotations

import argparse

from app.cli.errors import UserError


def cmd_serve(args: argparse.Namespace) -> int:
    import logging

    import uvicorn

    from app.server import create_app, uvicorn_config
    from app.settings import Settings

    try:
        settings = Settings.from_env(host=args.host, port=args.port, viser_port=args.viser_port, data_dir=args.data)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s:     %(name)s: %(message)s")
    settings.open_store().close()  # a locked, full or unwritable data folder: one line, not a start-up traceback
    _compile_simulator()
    base = f"http://{settings.host}:{settings.port}"
    print(f"mmlab: REST API on {base} (docs at /docs); data in {settings.data_dir}")
    print(f"mmlab: instructor's class view on {base}/class/view (it asks for the instructor token)")
    app = create_app(settings, hardware=args.hardware) if getattr(args, "hardware", None) else create_app(settings)
    uvicorn.Server(uvicorn_config(app, settings, log_level=args.log_level)).run()
    return 0


def _compile_simulator() -> None:
    """Every simulation entry point compiled or loaded from numba's disk cache in the background, one line
    per entry point as it becomes ready; the server answers meanwhile, and a run that needs an entry point
    not ready yet waits for it (the first start on a machine compiles for about half a minute, later starts
    load the cache in a few seconds)."""
    from sim.warmup import ORDER, Warmup

    print(f"mmlab: loading the compiled simulator in the background ({len(ORDER)} entry points: "
          f"{', '.join(ORDER)}; a first start on a machine compiles them)", flush=True)
    Warmup(lambda line: print(f"mmlab: simulator: {line}", flush=True)).start()
