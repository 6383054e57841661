"""Does the suite notice a public result that is wrong by a little?

Each mutant patches one public function (or method) of jaxmotion so that its result is off by
a small amount, then runs the tests that should notice it; a mutant is *caught* when at least
one of them fails. Usage (from the repository root, with the test extra installed)::

    python tools/mutants.py                 # every mutant, each against its tests
    python tools/mutants.py velocity first-contact
    python tools/mutants.py --list

The exit status is the number of mutants that survived. The patch is applied in the pytest
process itself (this file is loaded as a pytest plugin, ``-p mutants``, with the mutant named
in ``$JAXMOTION_MUTANT``), so nothing in the tree changes. Tests run with ``-x`` and without
xdist: a mutant costs the time of its test files up to the first failure.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

# name: (what is wrong, the test files (or node ids) that should catch it)
MUTANTS = {
    "objective-value": ("Objective.value 1% too large", ["tests/test_objectives.py"]),
    "acceleration-energy": ("AccelerationEnergy 1% too large", ["tests/test_objectives.py"]),
    "angular-acceleration": ("AngularAcceleration 1% too large", ["tests/test_objectives.py"]),
    "g2-defect": ("G2Defect 1% too large", ["tests/test_objectives.py"]),
    "barrier": ("AdmissibilityBarrier 1% too large", ["tests/test_objectives.py"]),
    "closeness": ("TangentCloseness 1% too large", ["tests/test_objectives.py"]),
    "report-objective": ("TuningReport.objective_final 1% too large",
                         ["tests/test_tune.py::test_smooth_data_gets_smoother"]),
    "report-signs": ("the tuning report's quaternion tangents in the aligned signs, not the input's",
                     ["tests/test_tune.py::test_reported_tangents_rebuild_the_tuned_motion_in_the_signs_passed_in"]),
    "velocity": ("Motion.velocity 1% too large", ["tests/test_motion.py"]),
    "first-contact": ("first_contact 0.05 early", ["tests/test_contact.py"]),
    "first-contact-moving-plane": ("first_contact_moving_plane 5% early", ["tests/test_contact.py"]),
}


def _scale_method(cls, name: str, factor: float) -> None:
    original = getattr(cls, name)
    type.__setattr__(cls, name, lambda self, *a, **k: factor * original(self, *a, **k))


def _replace_function(name: str, wrap) -> None:
    import jaxmotion
    from jaxmotion import _contact

    patched = wrap(getattr(_contact, name))
    setattr(_contact, name, patched)
    setattr(jaxmotion, name, patched)


def apply(mutant: str) -> None:
    """Patch jaxmotion as ``mutant`` says (in this process)."""
    import equinox as eqx
    import jax.numpy as jnp

    from jaxmotion import _motion, _objectives, _tune

    classes = {"acceleration-energy": "AccelerationEnergy", "angular-acceleration": "AngularAcceleration",
               "g2-defect": "G2Defect", "barrier": "AdmissibilityBarrier", "closeness": "TangentCloseness"}
    if mutant == "objective-value":
        _scale_method(_objectives.Objective, "value", 1.01)
    elif mutant in classes:  # value = weight * |residuals|^2
        _scale_method(getattr(_objectives, classes[mutant]), "residuals", 1.01**0.5)
    elif mutant == "report-objective":
        finish = _tune._finish

        def _finish(*args, **kwargs):
            mo = finish(*args, **kwargs)
            return eqx.tree_at(lambda m: m.tuning.objective_final, mo, 1.01 * mo.tuning.objective_final)

        _tune._finish = _finish
    elif mutant == "report-signs":
        align = _tune.align_quaternions

        def _align(q):
            aligned, signs, norm = align(q)
            return aligned, jnp.ones_like(signs), norm

        _tune.align_quaternions = _align
    elif mutant == "velocity":
        _scale_method(_motion.Motion, "velocity", 1.01)
    elif mutant == "first-contact":
        _replace_function("first_contact", lambda f: lambda *a, **k: f(*a, **k) - 0.05)
    elif mutant == "first-contact-moving-plane":
        _replace_function("first_contact_moving_plane", lambda f: lambda *a, **k: 0.95 * f(*a, **k))
    else:
        raise ValueError(f"unknown mutant {mutant!r}; known: {', '.join(MUTANTS)}")


def pytest_sessionstart(session) -> None:  # the plugin: patch once the conftest has set float64
    apply(os.environ["JAXMOTION_MUTANT"])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mutants", nargs="*", help="names (default: all)")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    args = parser.parse_args(argv)
    if args.list:
        for name, (what, tests) in MUTANTS.items():
            print(f"{name:28} {what}  [{' '.join(tests)}]")
        return 0
    names = args.mutants or list(MUTANTS)
    unknown = [n for n in names if n not in MUTANTS]
    if unknown:
        parser.error(f"unknown mutant(s) {', '.join(unknown)}; see --list")
    here = os.path.dirname(os.path.abspath(__file__))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([here, os.environ.get("PYTHONPATH", "")]))
    survived = 0
    for name in names:
        what, tests = MUTANTS[name]
        t0 = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "pytest", "-p", "mutants", "-x", "-q", "-p", "no:cacheprovider",
                              "-o", "addopts=", *tests], env=dict(env, JAXMOTION_MUTANT=name),
                             capture_output=True, text=True)
        caught = run.returncode == 1  # 1: tests failed; anything else (errors, no tests) is not a catch
        survived += not caught
        last = (run.stdout.strip().splitlines() or ["(no output)"])[-1]
        print(f"{'caught  ' if caught else 'SURVIVED'} {name:28} {what} ({time.perf_counter() - t0:.0f} s: {last})",
              flush=True)
    return survived


if __name__ == "__main__":
    sys.exit(main())
