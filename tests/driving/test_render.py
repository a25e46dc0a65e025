import dataclasses

import numpy as np
from PIL import Image

from richpref.driving.extension import query_states
from richpref.driving.render import query_figure, query_paths, render_gif, render_png
from richpref.driving.synthesis import QuerySynthesizer, SynthesisConfig
from richpref.learning.observation import ObservationModel


def test_png_and_gif(tmp_path, small_domain):
    png = render_png(small_domain, 0, tmp_path / "q.png")
    with Image.open(png) as image:
        assert image.format == "PNG"
        assert image.size[0] > 200 and image.size[1] > 400
        colours = image.convert("RGB").getcolors(maxcolors=1 << 20)
        assert len(colours) > 20  # a real drawing, not a blank canvas
    gif = render_gif(small_domain, 0, tmp_path / "q.gif")
    with Image.open(gif) as image:
        assert image.format == "GIF"
        assert image.n_frames >= small_domain.config.world.horizon + 1


def test_a_synthesised_query_renders_and_pool_queries_still_do(tmp_path, small_domain):
    synthesizer = QuerySynthesizer(
        small_domain,
        ObservationModel("rich", beta_c=5.65, beta_f=2.5),
        config=SynthesisConfig(steps=3, pool_starts=1, random_starts=1),
    )
    num_h = small_domain.hypotheses.shape[0]
    query = synthesizer.synthesize(np.full(num_h, 1.0 / num_h), rng=0)
    horizon = small_domain.config.world.horizon
    as_pool = dataclasses.replace(query, synthesised=False)
    for q, title in ((query, "synthesised query (env "), (as_pool, "pool query ")):
        paths, name = query_paths(small_domain, q)
        assert name.startswith(title)
        assert {p.shape for p in paths.values()} == {(horizon + 1, 4)}
        np.testing.assert_allclose(paths["A"][0], q.start, atol=1e-6)
        np.testing.assert_allclose(
            paths["other"][1:], small_domain.extension.train.other_states[q.env]
        )
        png = render_png(small_domain, q, tmp_path / "s.png")
        with Image.open(png) as image:
            assert image.format == "PNG"
            assert len(image.convert("RGB").getcolors(maxcolors=1 << 20)) > 20
        gif = render_gif(small_domain, q, tmp_path / "s.gif")
        with Image.open(gif) as image:
            assert image.format == "GIF" and image.n_frames >= horizon + 1
    paths, name = query_paths(small_domain, 3)
    env = small_domain.query_env[3]
    assert name == f"query 3 ({small_domain.extension.train.kinds[env]})"
    np.testing.assert_allclose(paths["A"][0], small_domain.extension.train.starts[env])
    np.testing.assert_allclose(paths["A"][1:], query_states(small_domain, 3)[0])
    assert query_figure(small_domain, 3).axes[0].get_title() == name
    with Image.open(render_png(small_domain, 3, tmp_path / "p.png")) as image:
        assert image.format == "PNG"
