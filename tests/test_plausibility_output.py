"""The decoder's plausibility figure: an output of the graph beside the likelihood, the same in torch,
read by the runtime (NaN from an older decoder), gated by generate.min_plausibility, shaded on the
manifold image."""

import numpy as np
import pytest
import torch

from artcg.config import with_overrides
from artcg.model.plots import HATCH, manifold_image, manifold_plausibility
from artcg.runtime import Runtime
from artcg.runtime.generator import Generator, LikelihoodError
from artcg.runtime.source import Source


def test_the_graph_and_torch_give_the_same_plausibility(small_run):
    model = Source(small_run).model
    rt = Runtime(small_run / "decoder.onnx")
    z = np.concatenate([model.X, model.manifold.grid(6), 3.0 * model.manifold.grid(3)])
    a = model.predict(z, plausibility=True)[3]
    b = rt.decode(z, plausibility=True)[3]
    assert a.shape == b.shape == (len(z),) and ((0 <= b) & (b <= 1)).all()
    assert np.abs(a - b).max() <= 1.0 / model.shape[0] + 1e-6  # one strand at a threshold may fall either way
    assert (a[:len(model.X)] == 1.0).all()  # a training style is within its own bounds
    assert len(rt.decode(z)) == 3  # the three outputs hosts unpack, unless asked


def test_unbounded_strands_are_counted(small_run):
    """A strand lifted far above what the training strands do at its root lowers the figure by 1/S."""
    model = Source(small_run).model
    dec = model._features_to_strands
    strands = torch.from_numpy(model.training_strands()[:1].copy())
    assert dec.plausible_share(strands).item() == 1.0
    strands[0, 5, -1, 1] += 5.0 * model.scalp_radius  # an antenna at root 5
    real = (np.linalg.norm(np.diff(strands.numpy()[0], axis=1), axis=-1).sum(-1) > 0).sum()
    assert dec.plausible_share(strands).item() == pytest.approx(1.0 - 1.0 / real)
    held = dec.bound(strands)
    assert (held[0, 5, :, 1] - held[0, 5, :1, 1]).max() <= dec.rise_max[5] + 1e-9  # and held to its bound


def test_an_older_decoder_reads_as_unknown_plausibility(small_run, tmp_path):
    import onnx

    proto = onnx.load(small_run / "decoder.onnx")
    out = [o for o in proto.graph.output if o.name == "plausibility"][0]
    proto.graph.output.remove(out)
    onnx.save(proto, tmp_path / "old.onnx")
    for png in small_run.glob("decoder_*.png"):
        (tmp_path / png.name.replace("decoder_", "old_")).write_bytes(png.read_bytes())
    rt = Runtime(tmp_path / "old.onnx")
    assert not rt.has_plausibility and np.isnan(rt.decode([[0.0, 0.0]], plausibility=True)[3]).all()


class _HalfPlausible:
    """A decoder whose every decode has half its strands held to their bounds."""

    def __init__(self, rt):
        self.rt, self.latent_dim, self.config = rt, rt.latent_dim, rt.meta["config"]
        self.scalp_center, self.scalp_radius, self.meta = rt.scalp_center, rt.scalp_radius, rt.meta

    def decode(self, latent, plausibility=False):
        out = self.rt.decode(latent)
        return (*out, np.full(len(out[0]), 0.5)) if plausibility else out


def test_min_plausibility_refuses_and_hosts_that_show_everything_do_not(small_run):
    dec = _HalfPlausible(Runtime(small_run / "decoder.onnx"))
    z = np.asarray(dec.rt.training_latent[0])
    assert Generator(dec).cards(z).plausibility == 0.5  # the default, 0: never refused
    strict = Generator(dec, with_overrides(Source(small_run / "decoder.onnx").config,
                                           {"generate": {"min_plausibility": 0.6}}))
    with pytest.raises(LikelihoodError, match="plausibility 0.500 < 0.6"):
        strict.cards(z)
    assert strict.cards(z, min_likelihood=0.0).plausibility == 0.5  # a host that shows every point


def test_the_manifold_image_shades_where_strands_were_held(small_run):
    model = Source(small_run).model
    img = np.asarray(manifold_image(model))
    plaus = manifold_plausibility(model)
    hatched = (img == HATCH).all(-1).any()
    assert hatched == bool((plaus < 1.0).any())
