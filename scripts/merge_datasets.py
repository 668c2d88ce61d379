#!/usr/bin/env python3
"""Merges rendered datasets into one index without copying a frame: `OUT/dataset.json` lists
every shard of each input, and `OUT/<k>_<shard>` is a symbolic link to the input's shard
directory (k = the input's position, 0-based). The training recipe reads the result like any
dataset (models/train/train_local.py --data OUT); the split of each shard is its own
(docs/dataset.md), so a clip held out in one input is held out in the merge.

  python3 scripts/merge_datasets.py --out out/local_data_pmix out/local_data_p out/local_data_pmesh \
      --variants 0:0 --variants 1:1,2

--variants K:V,V keeps only those rendering variants of input K (each shard is one clip's
variant), so a merge can keep the size of one input: above, a third of the frames are input
0's capsule bodies and two thirds input 1's meshes, every clip in both.

The inputs must agree on the crop side and the joints; their `body` fields (if any) are listed
in the merged index's `merged_from`."""
import argparse
import json
import os
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--variants", action="append", default=[], metavar="K:V,V")
    a = ap.parse_args()
    keep = {}
    for spec in a.variants:
        try:
            k, vs = spec.split(":")
            keep[int(k)] = {int(v) for v in vs.split(",")}
        except ValueError:
            sys.exit(f"--variants {spec!r}: expected K:V,V (input index, variants)")
        if not 0 <= int(k) < len(a.inputs):
            sys.exit(f"--variants {spec!r}: there is no input {k}")
    os.makedirs(a.out, exist_ok=True)
    merged, sources = None, []
    for k, src in enumerate(a.inputs):
        path = os.path.join(src, "dataset.json")
        try:
            ix = json.load(open(path))
        except (OSError, ValueError) as e:
            sys.exit(f"{path}: {e}")
        if merged is None:
            merged = {key: v for key, v in ix.items() if key not in ("shards", "body")}
            merged["shards"] = []
        for key in ("side", "joints"):
            if ix.get(key) != merged.get(key):
                sys.exit(f"{path}: {key} {ix.get(key)!r} differs from the first input's")
        shards = [s for s in ix["shards"] if k not in keep or s["variant"] in keep[k]]
        sources.append({"dir": os.path.abspath(src), "body": ix.get("body", "capsules"),
                        "variants": sorted(keep[k]) if k in keep else "all",
                        "shards": len(shards)})
        for s in shards:
            s = dict(s)
            name = f"{k}_{s['dir']}"
            link = os.path.join(a.out, name)
            target = os.path.abspath(os.path.join(src, s["dir"]))
            if os.path.lexists(link):
                os.remove(link)
            os.symlink(target, link)
            s["dir"] = name
            merged["shards"].append(s)
    merged["merged_from"] = sources
    with open(os.path.join(a.out, "dataset.json"), "w") as f:
        json.dump(merged, f, indent=1)
    print(f"{a.out}: {len(merged['shards'])} shards from {len(sources)} datasets")


if __name__ == "__main__":
    main()
