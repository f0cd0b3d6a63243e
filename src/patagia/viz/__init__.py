"""Views of flights and runs: offscreen video and stills, figures, the web viewer."""
