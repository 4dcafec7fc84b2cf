"""Cost of the identification's staggered windows (``dft_hop``): ``clearance bench``'s batch
(4096 scenarios x 20 s, open and closed loop, half of them faulty) simulated with the shipped
FDD file (``dft_hop = 4``) and with restart windows (``dft_hop = 1``, no first-window
deferral), interleaved, medians of 3 (kernel backend, 2 threads; a first call of each
compiles or loads the kernel and is not timed).

    python scripts/bench_hop.py
"""

import time

import clearance  # noqa: F401  (before numpy: keeps it off its AVX-512 kernels, README)

# isort: split
import numpy as np

from clearance.bench import bench_batch
from clearance.fdd.params import load_fdd
from clearance.simulation.engine import simulate
from clearance.simulation.plant import load_plant

plant = load_plant()
f4 = load_fdd()
f1 = f4._replace(dft_hop=1, dft_first_deferral=0.0)
b = bench_batch(4096, 20.0)
steps = 4096 * 2000
for mode in ("open_loop", "closed_loop"):
    for f in (f1, f4):
        simulate(b, plant, f, mode=mode)  # warm
    t = {1: [], 4: []}
    for _ in range(3):
        for f in (f1, f4):
            t0 = time.perf_counter()
            r = simulate(b, plant, f, mode=mode)
            t[f.dft_hop].append(time.perf_counter() - t0)
    m1, m4 = np.median(t[1]), np.median(t[4])
    print(f"{mode}: hop 1 {steps / m1 / 1e6:.2f} M steps/s, hop 4 {steps / m4 / 1e6:.2f} M steps/s"
          f" (ratio {m4 / m1:.3f}); identified {int(r.identified.sum())} of {b.size}", flush=True)
