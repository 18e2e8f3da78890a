"""Cut the absolute run-file paths a statistics file records down to the files' names.

    python scripts/strip_source_paths.py docs/results/*/*_stats.h5 [--check]

``shrinkwarp analyze --absolute-sources`` (before 2026-12-21: ``analyze`` without
``--relative-sources``) records the run files it pooled as absolute paths (``source``,
``sources_json`` and the entries of ``excluded_json``), which name folders of the machine that
made them. For a statistics file committed without its runs this rewrites each
absolute path as the file's name (relative names are kept), the convention of the older hand-cut
files: ``resolve_source`` then looks for it in the folder the caller works in. The file is copied
object by object into a new one, so that no old path stays behind in its free space, and the new
file replaces it only once written; its data and every other attribute are unchanged. Files
without absolute paths are left as they are, byte for byte, unless ``--compact`` (copy them
anyway: a file whose paths were cut by hand in place may still hold them in its free space).

``--check`` changes nothing: it lists the files that record absolute paths and exits with status
1 if there are any.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import h5py

from shrinkwarp.io import attr_text


def _cut(name: str) -> str:
    return os.path.basename(name) if os.path.isabs(name) else name


def _cut_excluded(entry: str) -> str:
    # "RUNFILE:REALISATION", the run file as recorded
    path, sep, realisation = entry.rpartition(":")
    return f"{_cut(path)}{sep}{realisation}" if sep else entry


def recorded_paths(path) -> list[str]:
    """The absolute paths among the run files a statistics file records."""
    with h5py.File(path, "r") as f:
        attrs = {k: attr_text(f.attrs[k]) for k in ("source", "sources_json", "excluded_json") if k in f.attrs}
    names = [attrs.get("source", "")] + json.loads(attrs.get("sources_json", "[]"))
    names += [e.rpartition(":")[0] for e in json.loads(attrs.get("excluded_json", "[]"))]
    return sorted({n for n in names if n and os.path.isabs(n)})


def strip(path, *, compact: bool = False) -> list[str]:
    """Rewrite ``path`` without the absolute paths it records; returns them (none: the file is
    untouched, or with ``compact`` copied all the same)."""
    path = Path(path)
    absolute = recorded_paths(path)
    if not absolute and not compact:
        return []
    new = path.with_name(path.name + ".strip-tmp")
    try:
        with h5py.File(path, "r") as src, h5py.File(new, "w") as dst:
            # each attribute written once, with its final value: a value overwritten would stay
            # in the heap of the new file
            cut = {
                "source": _cut,
                "sources_json": lambda v: json.dumps([_cut(s) for s in json.loads(v)]),
                "excluded_json": lambda v: json.dumps([_cut_excluded(e) for e in json.loads(v)]),
            }
            for key, value in src.attrs.items():
                if key in cut:
                    dst.attrs[key] = cut[key](attr_text(value))
                else:
                    dst.attrs.create(key, value, dtype=src.attrs.get_id(key).dtype)
            for key in src:
                src.copy(src[key], dst, name=key)
        os.replace(new, path)
    finally:
        new.unlink(missing_ok=True)
    return absolute


def holds_bytes(path, texts) -> bool:
    data = Path(path).read_bytes()
    return any(t.encode() in data for t in texts)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stats", nargs="+", type=Path, help="statistics files")
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if any file records an absolute path")
    parser.add_argument("--compact", action="store_true",
                        help="copy every file object by object, also those without absolute paths (drops free space)")
    args = parser.parse_args(argv)
    found = 0
    for path in args.stats:
        if not path.is_file():
            parser.error(f"{path}: no such file")
        absolute = recorded_paths(path)
        if args.check:
            if absolute:
                found += 1
                print(f"{path}: {len(absolute)} absolute path(s), e.g. {absolute[0]}")
            continue
        if absolute or args.compact:
            strip(path, compact=args.compact)
            if recorded_paths(path) or holds_bytes(path, absolute):
                print(f"{path}: an absolute path is still in the file", file=sys.stderr)
                return 1
            print(f"{path}: {len(absolute)} absolute path(s) cut to file names" + (", compacted" if args.compact else ""))
    if args.check and found:
        print(f"{found} of {len(args.stats)} file(s) record absolute paths")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
