"""The ``fieldste`` command: one entry point with subcommands.

Subcommands register themselves in :data:`COMMANDS` as ``name -> (add_arguments, run)``; ``run(args)`` returns
the process exit code. Errors a user can fix (a bad config, a malformed scenario file) print one clear line and
exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable, Dict, List, Optional, Tuple

from fieldste.config import ENV_NAMES, ConfigError
from fieldste.scenarios import ScenarioError

AddArgs = Callable[[argparse.ArgumentParser], None]
Run = Callable[[argparse.Namespace], int]
COMMANDS: Dict[str, Tuple[str, AddArgs, Run]] = {}


def command(name: str, help_text: str):
    def deco(fn_pair):
        COMMANDS[name] = (help_text, fn_pair[0], fn_pair[1])
        return fn_pair
    return deco


# ------------------------------------------------------------------------------------------------ scenarios
def _scenarios_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", default="env1", help=f"one of {list(ENV_NAMES)} or a YAML config path")
    p.add_argument("--n", type=int, default=1000, help="number of scenarios")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="-", help="output JSON Lines file ('-' = stdout)")


def _scenarios_run(args: argparse.Namespace) -> int:
    from fieldste.config import load_env_config
    from fieldste.scenarios import generate_scenarios
    scs = generate_scenarios(load_env_config(args.env), args.n, args.seed)
    text = "".join(sc.to_json() + "\n" for sc in scs)
    if args.out == "-":
        sys.stdout.write(text)
    else:
        Path(args.out).write_text(text)
    return 0


command("scenarios", "write reproducible scenarios as JSON Lines")((_scenarios_args, _scenarios_run))


# ------------------------------------------------------------------------------------------------ evaluate
def _evaluate_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", default="env1", help=f"one of {list(ENV_NAMES)} or a YAML config path")
    p.add_argument("--policy", default="infotaxis", help="infotaxis, entrotaxis, or onnx:PATH")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenarios", default=None, help="JSON Lines scenario file instead of drawing from --seed")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--headings", type=int, default=None, help="candidate headings (information policies)")
    p.add_argument("--json", default=None, help="write the summary JSON here")
    p.add_argument("--no-progress", action="store_true")


def _evaluate_run(args: argparse.Namespace) -> int:
    from fieldste.evaluate import evaluate, format_table, load_scenarios_for
    if args.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {args.episodes}")
    scs = load_scenarios_for(args.env, args.episodes, args.seed, args.scenarios)
    kwargs = {"n_headings": args.headings} if args.headings else {}
    summary = evaluate(args.env, args.policy, scs, args.seed, workers=args.workers, policy_kwargs=kwargs,
                       progress=not args.no_progress)
    if args.scenarios:
        summary["scenarios_file"] = args.scenarios
    if summary["episodes"]:
        print(format_table(summary))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")
    if summary.get("interrupted"):
        print(f"fieldste evaluate: interrupted after {summary['episodes']} of {summary['episodes_requested']} "
              f"episodes; the table covers those" + (f", and {args.json} holds them, marked \"interrupted\": true"
                                                    if args.json else ""), file=sys.stderr)
        return 130
    return 0


command("evaluate", "evaluate a policy over many episodes (Table IV columns)")((_evaluate_args, _evaluate_run))


# ------------------------------------------------------------------------------------------------ monitor
def _monitor_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint to connect to (repeatable; default tcp/127.0.0.1:7448, the telemetry "
                        "port, unless --listen)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint to listen on (repeatable)")
    p.add_argument("--mode", default="peer", choices=("peer", "client"), help="zenoh session mode")
    p.add_argument("--robot", default="*", help="robot id to watch, or * for every robot (default)")
    p.add_argument("--once", action="store_true", help="collect for --duration s, print one snapshot and exit")
    p.add_argument("--png", default=None, metavar="FILE", help="write the map as PNG (each refresh; at the end "
                   "with --once)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds to collect (--once: default 2) or to run the live view (default: until Ctrl-C)")
    p.add_argument("--interval", type=float, default=1.0, metavar="S", help="live view refresh period")
    p.add_argument("--foxglove", action="store_true", help="serve the telemetry to Foxglove over its WebSocket "
                   "protocol instead of the dashboard (needs the viz extra; layout deploy/foxglove-layout.json)")
    p.add_argument("--port", type=int, default=8765, help="--foxglove: WebSocket port (default 8765)")
    p.add_argument("--host", default="127.0.0.1", help="--foxglove: address to serve on (default 127.0.0.1)")


def _monitor_run(args: argparse.Namespace) -> int:
    if args.foxglove:
        from mission.foxglove import run_cli
        return run_cli(args)
    from mission.monitor import run
    return run(args)


command("monitor", "live view of robots' telemetry over Zenoh (dashboard, PNG map)")((_monitor_args, _monitor_run))


# ------------------------------------------------------------------------------------------------ demo
def _demo_args(p: argparse.ArgumentParser) -> None:
    from mission.demo import add_arguments
    add_arguments(p)


def _demo_run(args: argparse.Namespace) -> int:
    from mission.demo import run_cli
    return run_cli(args)


command("demo", "a headless simulated mission on the embedded lab config (--hil: real drivers on emulators)")(
    (_demo_args, _demo_run))


# ------------------------------------------------------------------------------------------------ mission
def _mission_args(p: argparse.ArgumentParser) -> None:
    from mission.launch import add_arguments
    add_arguments(p)


def _mission_run(args: argparse.Namespace) -> int:
    from mission.launch import run_cli
    return run_cli(args)


command("mission", "run (or --resume, or --check) a mission from a config")((_mission_args, _mission_run))


# ------------------------------------------------------------------------------------------------ replay
def _replay_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="a mission log (mission.jsonl)")
    p.add_argument("--tol", type=float, default=1e-9, help="relative tolerance of the comparison")
    p.add_argument("--mcap", default=None, metavar="FILE", help="instead, convert the log into an MCAP file with "
                   "the Foxglove live view's channels (needs the viz extra)")
    p.add_argument("--force", action="store_true", help="--mcap: overwrite an existing FILE")


def _replay_run(args: argparse.Namespace) -> int:
    if args.mcap:
        from mission.mcap_export import run_cli as mcap_cli
        return mcap_cli(args)
    from mission.replay import run_cli
    return run_cli(args)


command("replay", "recompute the estimate from a mission log and check it matches")((_replay_args, _replay_run))


# ------------------------------------------------------------------------------------------------ main
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fieldste", description="Gas source term estimation field controller")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (help_text, add_args, _) in COMMANDS.items():
        add_args(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command][2](args)
    except (ConfigError, ScenarioError, ValueError, FileNotFoundError) as exc:
        print(f"fieldste {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
