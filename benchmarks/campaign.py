"""Campaign throughput: episodes per minute with 1 and 2 local workers and with Ray.

Each configuration runs the same campaign (same root seed, so the same episodes) into a fresh
folder through :func:`mobitasc.experiments.campaign.run_campaign`, and its rate is
``episodes / wall time`` as a user sees it: the pool's (or the local Ray's) start-up is included,
which weighs less the more episodes are run. The episode is the real pick-and-place episode on a
short scenario (one can) unless told otherwise. Prints one line per configuration and, as its last
line, one JSON object ``{"local_1_epm": .., "local_2_epm": .., "ray_epm": .., "episodes": ..}``
(``ray_epm`` is null when ray is not installed).

    python benchmarks/campaign.py [--episodes 8] [--set cans.count=1 ...] [--episode module:function]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import pathlib
import sys
import tempfile

from mobitasc.experiments.campaign import DEFAULT_EPISODE, run_campaign
from mobitasc.experiments.campaign_workers import resolve_episode
from mobitasc.experiments.scenario import load_scenario


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=8, help="episodes per configuration")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=None,
        help="scenario override key.path=value (default: cans.count=1)",
    )
    parser.add_argument(
        "--episode", default=DEFAULT_EPISODE, help="episode function: a shipped one (pick_and_place) or module:function"
    )
    parser.add_argument("--seed", type=int, default=0, help="root seed of the campaign")
    args = parser.parse_args()
    scenario = load_scenario(overrides=args.overrides or ["cans.count=1"], seed=args.seed)
    episode = resolve_episode(args.episode)
    configurations = [("local_1_epm", "local", 1), ("local_2_epm", "local", 2)]
    if importlib.util.find_spec("ray") is not None:
        configurations.append(("ray_epm", "ray", 2))
    else:
        print("ray is not installed: no Ray figure (pip install 'mobitasc[ray]')", file=sys.stderr)
    result: dict = {"local_1_epm": None, "local_2_epm": None, "ray_epm": None, "episodes": args.episodes}
    with tempfile.TemporaryDirectory(prefix="campaign-bench-") as folder:
        for key, backend, workers in configurations:
            summary = run_campaign(
                scenario,
                args.episodes,
                pathlib.Path(folder) / key,
                episode=episode,
                backend=backend,
                workers=workers,
                progress=False,
            )
            result[key] = summary["episodes_per_minute"]
            print(
                f"{backend} x{workers}: {summary['episodes_per_minute']:.1f} episodes/min "
                f"({args.episodes} in {summary['wall_s']:.1f} s, success {summary['successes']}/{args.episodes}, "
                f"median episode {summary['episode_wall_s']['p50']:.2f} s)"
            )
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
