"""Random FMI call sequences in the native C host, counted: crashes and fmi2Fatal statuses.

    .venv/bin/python benchmarks/host_fuzz.py --fmu valve.fmu [--sequences 500] [--length 200]

Each sequence (tests/native/host_fuzz.py: random calls in any order, with NaN, infinities
and the extremes of a double, value references that do not exist, strings of any bytes as
instance name, GUID, resource URI, string value and log category, random and damaged bytes
as serialized states) runs in a fresh process of the C test host (tests/native/fmi2_host.c,
compiled here) started with ``env -i PATH=/usr/bin:/bin``. Prints how many sequences
crashed the host, how many calls returned fmi2Fatal (FMI requires none here), how many
states fmi2DeSerializeFMUstate made that fmi2SetFMUstate then refused, how many outputs were
not UTF-8, and every status counted. tests/test_native_host.py runs 8 sequences on every
change. Not a test: it prints figures (about 0.3 s per sequence).
"""

import argparse
import collections
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "src"), str(ROOT / "tests" / "native")]

import host_fuzz  # noqa: E402
from valve_tools.packaging import native  # noqa: E402

CLEAN_ENV = {"PATH": "/usr/bin:/bin"}


def main(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--fmu", default=str(ROOT / "valve.fmu"),
                        help="FMU to run (default: valve.fmu in the repository)")
    parser.add_argument("--sequences", type=int, default=500,
                        help="random call sequences, each in a fresh host process (default "
                             "%(default)s)")
    parser.add_argument("--length", type=int, default=200,
                        help="calls per sequence (default %(default)s)")
    parser.add_argument("--seed", type=int, default=1000,
                        help="seed of the first sequence; the next ones count up (default "
                             "%(default)s)")
    args = parser.parse_args(argv)
    from fmpy import read_model_description
    md = read_model_description(args.fmu)
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        extracted = tmp / "extracted"
        zipfile.ZipFile(args.fmu).extractall(extracted)
        host = native.compile_program(ROOT / "tests" / "native" / "fmi2_host.c", tmp / "host")
        target = host_fuzz.make_target(host, extracted, md.guid, vrs, tmp, CLEAN_ENV,
                                       damaged=50)
        library = extracted / "binaries" / "linux64" / "PoppetValve.so"
        crashed, fatal, unusable, not_utf8, odd = [], 0, 0, 0, 0
        statuses = collections.Counter()
        for seed in range(args.seed, args.seed + args.sequences):
            script = host_fuzz.random_script(np.random.default_rng(seed), target, args.length)
            outcome = host_fuzz.run(host, library, script, CLEAN_ENV)
            if outcome.crashed:
                crashed.append(seed)
            fatal += outcome.fatal
            unusable += outcome.unusable_states
            not_utf8 += outcome.not_utf8
            odd += len(outcome.odd_statuses)
            statuses.update(outcome.statuses)
    calls = sum(statuses.values())
    print(f"{args.sequences} random call sequences of {args.length} calls (seeds {args.seed}-"
          f"{args.seed + args.sequences - 1}), {calls:,d} FMI calls, in the C host with "
          f"env -i PATH=/usr/bin:/bin")
    print(f"  crashes (host exit not 0, signal, abort)  {len(crashed):6d}"
          + (f"  seeds {crashed[:20]}" if crashed else ""))
    print(f"  fmi2Fatal statuses                        {fatal:6d}")
    print(f"  states made but not restorable            {unusable:6d}")
    print(f"  outputs not UTF-8                         {not_utf8:6d}")
    print(f"  statuses not FMI's                        {odd:6d}")
    print("  statuses: " + ", ".join(f"{name} {statuses[name]:,d}"
                                     for name in host_fuzz.STATUSES + ("FATAL",)))


if __name__ == "__main__":
    main()
