"""Writing a solution file: rodopt's direct HDF5 writer against xarray's ``to_netcdf``.

    python benchmarks/bench_io.py [--repeat N]

Prints, per mesh size, the median time of each writer and their ratio, measured side by side in
one process, and checks that xarray reads the two files as identical datasets.
"""
import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import xarray as xr

import rodopt
from rodopt.io import solution_dataset, write_solution


def median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    print(f"{'T':>6} {'nodes':>7} {'xarray ms':>10} {'rodopt ms':>10} {'ratio':>6}")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        for T, per_turn in ((6.0, 40), (13.0, 100), (50.0, 100)):
            s = rodopt.solve({"domain": {"T": T}, "mesh": {"per_turn": per_turn}})
            an = rodopt.analyze(s)
            slow = median_time(lambda: solution_dataset(s, an, {}).to_netcdf(d / "x.nc", engine="h5netcdf"),
                               args.repeat)
            fast = median_time(lambda: write_solution(d / "r.nc", s, an, {}), args.repeat)
            with xr.open_dataset(d / "x.nc", engine="h5netcdf") as a, xr.open_dataset(d / "r.nc", engine="h5netcdf") as b:
                assert a.load().identical(b.load())
            print(f"{T:6g} {s.x.size:7d} {1e3 * slow:10.2f} {1e3 * fast:10.2f} {fast / slow:6.3f}")


if __name__ == "__main__":
    main()
