from microvib.config import default_model_text


def model_with(tmp_path, legs_line):
    """The default model file with one more line in [legs]."""
    text = default_model_text().replace("[legs]\n", "[legs]\n" + legs_line + "\n")
    path = tmp_path / "model.toml"
    path.write_text(text)
    return path
