"""Coverage-guided fuzzing with atheris (libFuzzer):

    python -m fuzz.run frames -runs=100000          # the CI-sized run
    python -m fuzz.run config -max_total_time=3600  # a longer run (any libFuzzer option)
    python -m fuzz.run map corpus_dir/

Targets: frames (decoder, validator and the gateway's receive path), config, map. A finding is any
exception other than the target's own rejection, or a broken invariant (see fuzz/targets.py).
"""

from __future__ import annotations

import sys
import warnings


def main() -> None:
    warnings.filterwarnings("ignore")
    import atheris

    if len(sys.argv) < 2 or sys.argv[1] not in ("frames", "config", "map"):
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    target = sys.argv.pop(1)
    with atheris.instrument_imports(include=["gateway", "verifier", "fuzz"]):
        import gateway.app  # noqa: F401 - instrumented: the receive path the frames go through
        from fuzz import targets
    fn = {"frames": targets.check_frame, "config": targets.check_config, "map": targets.check_map}[target]
    if target == "frames":
        targets.gateway()                                 # build once, outside the fuzz loop

    def one(data: bytes) -> None:
        fn(data)

    atheris.Setup(sys.argv, one)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
