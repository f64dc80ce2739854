"""Random runs of the model for ``benchmarks/mutation.py --part differential``: the state each
run ends in, under one mutant or none, so that a survivor no test kills can be compared with
the original on runs no test was written for.

Started in the copy of mutmut's mutants (its cwd, as ``mutant_worker.py``), with the mutant
in MUTANT_UNDER_TEST (empty: the original). Arguments: how many runs, the first seed. Prints
one JSON list, [seed, the run's end] per run: (t, x, v, direction, the next step, the event
counts), or the error it raised.

Each run (seeded, the same under every mutant): a fully filled chamber (x_air = 0, so that
the liquid's c acts throughout) of a metre's stroke, its poppet of 1 g to 10 kg, c of 0.05
to 1000 N s2/m2 (Eq. (8) through the density), spring, friction, gravity, tolerance, floors
and h drawn from their ranges' typical values; two to eight held commands of random net
force (mostly opening) at a speed scale of 0.1 to 1000 m/s, each held over one to six host
calls of 0.05 to 5 times the smaller of h and the motion's time scale m / (c v).
"""

import json
import math
import os
import random
import sys

P_AMB, P_UP = 1.0e5, 5.0e5  # Pa absolute


def run(seed, ValveModel, base):
    draw = random.Random(seed)
    m, c = draw.choice([1e-3, 1e-2, 0.1, 1.0, 3.0, 10.0]), draw.choice(
        [0.05, 0.2, 0.5, 0.9, 1.0, 5.0, 1e3])
    params = base.with_changes(
        m=m, k=draw.choice([0.0, 0.0, 1e2, 1e3, 1e4]), f=draw.choice([0.0, 0.1, 1.0]),
        g=draw.choice([0.0, 9.80665]), tolerance=draw.choice([1e-2, 3e-3, 1e-4]),
        x_floor=draw.choice([1.0, 1e-3]), v_floor=draw.choice([100.0, 10.0, 1e-2]),
        h=draw.choice([1e-2, 3e-3, 1e-3]))
    params = params.with_changes(rho_oil=c / params.damping(1.0))
    model = ValveModel(params)
    speed = draw.choice([0.1, 1.0, 10.0, 100.0, 1e3])
    scale = min(params.h, m / (c * speed))  # s, the motion's time scale
    t = 0.0
    try:
        for _ in range(draw.randint(2, 8)):
            net = draw.choice([1, 1, 1, -1]) * c * speed ** 2 * draw.uniform(0.2, 3.0)
            p_command = P_AMB + (net - model.driving_force(P_AMB, P_UP)) / params.A_piston
            p_command = min(max(p_command, 0.0), 1e9)
            for _ in range(draw.randint(1, 6)):
                t += draw.choice([0.05, 0.2, 0.5, 1.0, 2.0, 5.0]) * draw.uniform(0.5, 1.5) * scale
                model.advance(t, p_command, P_UP)
    except (ValueError, ArithmeticError) as error:
        return ["error", type(error).__name__, str(error)]
    return [model.t, model.x, model.v, model.direction, model.step, sorted(model.counts.items())]


def main():
    runs, first = int(sys.argv[1]), int(sys.argv[2])
    sys.path.insert(0, os.path.join(os.getcwd(), "src"))
    mutant = os.environ.get("MUTANT_UNDER_TEST")
    if mutant:
        from mutmut.mutation.trampoline import set_mutant_under_test
        set_mutant_under_test(mutant)
    from valve_model import ValveModel, ValveParameters
    base = ValveParameters.reference().with_changes(x_air=0.0, x_c=0.0, x_stroke=1.0)
    ends = [[seed, run(seed, ValveModel, base)] for seed in range(first, first + runs)]
    json.dump(ends, sys.stdout)


if __name__ == "__main__":
    main()
