#!/usr/bin/env python3
"""Prepare a dataset on a Ray cluster: one Ray task per shard, each calling the splatbake CLI.

    python scripts/ray_batch.py SOURCE OUT_DIR --shards 16 [--address auto] [--num-cpus 2] \
        [--splatbake PATH] [-- extra batch flags, e.g. --fill --texture propagate]

Every task runs `splatbake batch SOURCE -o OUT_DIR --shard K/N --resume ...` (so a rerun skips
finished objects) and returns its exit code and the parsed `manifest.K-of-N.jsonl`; the driver
merges them into OUT_DIR/manifest.jsonl and exits 1 if any object failed.
"""
import argparse
import json
import os
import subprocess
import sys

import ray


@ray.remote
def run_shard(splatbake, source, out_dir, index, count, extra):
    cmd = [splatbake, "--progress", "none", "batch", source, "-o", out_dir,
           "--shard", f"{index}/{count}", "--resume"] + extra
    proc = subprocess.run(cmd, capture_output=True, text=True)
    manifest = os.path.join(out_dir, f"manifest.{index}-of-{count}.jsonl" if count > 1 else "manifest.jsonl")
    lines = []
    if os.path.exists(manifest):
        with open(manifest) as f:
            lines = [json.loads(l) for l in f if l.strip()]
    return {"shard": index, "returncode": proc.returncode, "stderr": proc.stderr[-2000:], "results": lines}


def main():
    argv = sys.argv[1:]
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source")
    p.add_argument("out_dir")
    p.add_argument("--shards", type=int, default=4)
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local one)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local cluster")
    p.add_argument("--splatbake", default=os.environ.get("SPLATBAKE", "splatbake"))
    args = p.parse_args(argv)
    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=args.num_cpus, include_dashboard=False)
    os.makedirs(args.out_dir, exist_ok=True)
    source = os.path.abspath(args.source)
    out_dir = os.path.abspath(args.out_dir)
    futures = [run_shard.remote(os.path.abspath(args.splatbake) if os.path.exists(args.splatbake) else args.splatbake,
                                source, out_dir, k, args.shards, extra) for k in range(args.shards)]
    shards = ray.get(futures)
    merged = [r for s in sorted(shards, key=lambda s: s["shard"]) for r in s["results"]]
    with open(os.path.join(out_dir, "manifest.jsonl"), "w") as f:
        for r in merged:
            f.write(json.dumps(r) + "\n")
    failed = [r for r in merged if r.get("status") == "error"]
    ok = sum(1 for r in merged if r.get("status") in ("ok", "skipped"))
    print(json.dumps({"shards": args.shards, "ok": ok, "failed": len(failed)}))
    for s in shards:
        if s["returncode"] not in (0, 1):
            print(f"shard {s['shard']} crashed ({s['returncode']}): {s['stderr']}", file=sys.stderr)
            return 2
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
