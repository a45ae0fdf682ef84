"""Regenerate the figures in docs/ (python docs/make_figures.py): the force plate's channel layout."""

from pathlib import Path

from microvib.files.plate_file import load_plate
from microvib.files import write_bytes
from microvib.report.plots import plate_layout_figure

if __name__ == "__main__":
    import io
    from importlib import resources

    plate = load_plate(resources.files("microvib.data").joinpath("example_plate.toml"))
    buf = io.BytesIO()
    plate_layout_figure(plate).savefig(buf, format="png", dpi=100)
    write_bytes(Path(__file__).with_name("plate_layout.png"), buf.getvalue())
