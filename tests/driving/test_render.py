from PIL import Image

from richpref.driving.render import render_gif, render_png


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
