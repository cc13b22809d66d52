"""Freeze a trained model into an ONNX decoder: latent -> strands, variance, likelihood.

    python export.py RUN_DIR [--out decoder.onnx] [--dtype float32|float64]

Writes RUN_DIR/decoder.onnx by default, and <stem>_manifold-<hash>.png and
<stem>_hair-<hash>.png (the card texture) beside it: named by content, the images
first, so a decoder only ever names its own images. --out must end in .onnx and may
not be one of the run's own files.
The graph is checked (onnx.checker, full) and run with onnxruntime against the
torch model on a latent grid over the manifold and random points beyond it;
when strands differ by more than 1e-4 scalp radii nothing is written and the
exit status is 1. The measured figure is printed either way. Hosts decode with
artcg.runtime.decoder (numpy + onnxruntime only) or any ONNX runtime.
"""

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, ROOT)

from artcg.config import CARD_ALIASES, HOST_TABLES, add_config_options, overrides, resolved, with_overrides  # noqa: E402,E501
from artcg.model.export import ExportError, export  # noqa: E402
from artcg.files import RUN_FILES, InputError, check_output, recover_run  # noqa: E402
from artcg.model.hair_model import load_model  # noqa: E402


def _tolerance(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0 <= value <= 1:  # NaN fails too
        raise argparse.ArgumentTypeError(f"{value} is not in [0, 1] scalp radii")
    return value


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", help="run directory written by train.py")
    ap.add_argument("--out", help="ONNX file to write (default RUN_DIR/decoder.onnx)")
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    ap.add_argument("--tolerance", type=_tolerance, default=1e-4,
                    help="max strand error allowed, scalp radii (0-1; 0 demands exact parity)")
    add_config_options(ap, CARD_ALIASES + ("--min-likelihood", "--min-plausibility"), HOST_TABLES)
    args = ap.parse_args(argv)
    out = args.out or os.path.join(args.run_dir, "decoder.onnx")
    recover_run(args.run_dir)  # the run a killed train.py moved aside comes back first
    try:
        model = load_model(args.run_dir)
        # what hosts read from the decoder's metadata: the model's config with --set and the flags over it
        model.config = with_overrides(resolved(model.config), overrides(args))
        run_files = {os.path.realpath(os.path.join(args.run_dir, f)) for f in RUN_FILES}
        if os.path.realpath(out) in run_files:
            raise InputError(f"{out} is one of the run's own files; choose another --out")
        check_output(out, (".onnx",), "decoder")
        r = export(model, out, args.dtype, args.tolerance)
    except (InputError, ExportError) as exc:  # ConfigError is an InputError
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"error: {out}: cannot write the decoder ({exc.strerror or exc})", file=sys.stderr)
        return 1
    print(f"parity ({r['points_checked']} latent points, {args.dtype}): max strand error "
          f"{r['max_strand_error_units']:.3g} mesh units = {r['max_strand_error_radii']:.3g} scalp radii "
          f"(limit {args.tolerance:g}); variance {r['max_variance_error']:.3g}, likelihood "
          f"{r['max_likelihood_error']:.3g}")
    print(f"wrote {out} ({r['bytes'] / 1e6:.2f} MB, ops: {', '.join(r['ops'])})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
