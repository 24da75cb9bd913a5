"""``warphop view``: the interactive browser viewer (registered in warphop.cli.SUBCOMMAND_MODULES)."""

from __future__ import annotations

import sys
import time


def add_subcommands(subparsers) -> None:
    from warphop.cli import _finite_floats, _positive_int

    v = subparsers.add_parser(
        "view", help="interactive browser viewer: live hoppers side by side, plots, trajectory playback",
        description="Start a viser server showing PPO, PID and tuned-PID hoppers simulated live side by side "
                    "(or any --controllers), with GUI controls, live plots and playback of saved trajectories. "
                    "Open the printed URL in a browser; Ctrl-C stops it.")
    v.add_argument("--host", default="127.0.0.1",
                   help="interface to bind (default 127.0.0.1: this machine only; 0.0.0.0 exposes the viewer, "
                        "including its file-loading controls, to the network)")
    v.add_argument("--port", type=_positive_int("--port"), default=8080, help="TCP port (default 8080)")
    v.add_argument("--controllers", nargs="+", default=None, metavar="SPEC",
                   help="one --controller spec per hopper (default: the shipped PPO policy, pid, "
                        "pid:assets/pid_tuned.json, where present)")
    v.add_argument("--asset", default=None, help="USD file of the robot (default: the shipped asset)")
    v.add_argument("--init-pos", nargs=3, type=_finite_floats("--init-pos"), default=[0.0, 0.0, 1.0],
                   metavar=("X", "Y", "Z"), help="initial body COM position in each lane [m] (default 0 0 1)")
    v.add_argument("--target", nargs=3, type=_finite_floats("--target"), default=[0.0, 0.0, 1.3],
                   metavar=("X", "Y", "Z"), help="initial commanded (x*, y*, apex z*) [m] (default 0 0 1.3)")
    v.add_argument("--trajectory", default=None, metavar="FILE.npz", help="open this trajectory in playback")
    v.add_argument("--speed", type=_finite_floats("--speed", positive=True), default=1.0,
                   help="simulated / wall-clock time (default 1)")
    v.add_argument("--paused", action="store_true", help="start paused")
    v.add_argument("--seed", type=int, default=0, help="seed of the domain-randomisation draws")
    v.add_argument("--device", default="cpu", help="Warp device (default cpu)")
    v.add_argument("--verbose", action="store_true", help="viser's own log")
    v.add_argument("--screenshot", default=None, metavar="FILE.png",
                   help="instead of serving: open the viewer in headless Chromium, wait --warmup seconds, "
                        "save a screenshot and exit (how docs/figures/viewer.png is made)")
    v.add_argument("--warmup", type=_finite_floats("--warmup", positive=True), default=6.0,
                   help="simulated seconds before --screenshot, then paused, so the picture is reproducible "
                        "(default 6)")
    v.set_defaults(func=cmd_view)


def cmd_view(args) -> int:
    try:
        from warphop.viewer.app import Viewer, ViewerConfig
    except ImportError as exc:  # viser is the optional `view` extra
        raise SystemExit(f"warphop view: needs viser (pip install 'warphop[view]'): {exc}") from None
    try:
        viewer = _make_viewer(Viewer, ViewerConfig, args)
    except (OSError, ImportError, RuntimeError) as exc:  # a policy file that is missing, a loader not installed
        print(f"warphop view: error: {exc}", file=sys.stderr)
        return 2
    print(f"warphop view: {viewer.url}  ({', '.join(h.name for h in viewer.hoppers)}); Ctrl-C stops",
          file=sys.stderr, flush=True)
    for note in viewer.notices:
        print(f"  note: {note}", file=sys.stderr)
    if args.screenshot:
        from warphop.viewer.browser import screenshot

        viewer.start()
        try:
            viewer.step(int(round(args.warmup / 0.01)))  # simulated time, whatever the machine's speed
            deadline = time.time() + 120.0
            while viewer.state_summary()["hoppers"][0]["time"] < args.warmup - 1e-6 and time.time() < deadline:
                time.sleep(0.05)
            screenshot(viewer.url, args.screenshot, warmup_s=1.0)
        except RuntimeError as exc:  # no Chromium
            print(f"warphop view: error: {exc}", file=sys.stderr)
            return 2
        finally:
            viewer.stop()
        print(f"warphop view: wrote {args.screenshot}", file=sys.stderr)
        return 0
    viewer.serve_forever()
    return 0


def _make_viewer(Viewer, ViewerConfig, args):
    # --screenshot starts paused and steps a fixed simulated warm-up, so the picture is reproducible
    return Viewer(ViewerConfig(host=args.host, port=args.port, controllers=args.controllers, asset=args.asset,
                               init_pos=tuple(args.init_pos), target=tuple(args.target),
                               trajectory=args.trajectory, speed=args.speed,
                               start_paused=args.paused or bool(args.screenshot),
                               seed=args.seed, device=args.device, verbose=args.verbose))
