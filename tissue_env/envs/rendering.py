"""Rendering shared by the environments: an RGB frame of the tissue, shown
in a matplotlib window for render_mode "human"."""
from __future__ import annotations

import importlib.util

from tissue_env._checks import invalid

_NON_INTERACTIVE = ("agg", "pdf", "ps", "svg", "cairo", "template", "pgf")


def render_modes() -> list[str]:
    """The render modes this install can honour, for an env's ``metadata["render_modes"]``.

    ``"rgb_array"`` always (the frame is drawn with numpy); ``"human"`` only where matplotlib is installed
    (the ``plot`` extra), looked up without importing it.  Gymnasium's ``check_env`` builds one env per
    listed mode, so a mode that cannot be built must not be listed.

    :returns: ``["rgb_array", "human"]`` or ``["rgb_array"]``.
    """
    return ["rgb_array"] + (["human"] if importlib.util.find_spec("matplotlib") is not None else [])


def require_matplotlib(what):
    """Raise ImportError at construction, not at the first frame, when matplotlib is missing.

    :param what: what needs it, for the message (e.g. ``"render_mode='human'"``).
    :raises ImportError: naming the extra to install.
    """
    if importlib.util.find_spec("matplotlib") is None:
        raise ImportError(f"{what} draws with matplotlib, which is not installed; install the 'plot' extra "
                          f"(pip install 'tissue_env[plot]') or use render_mode='rgb_array'")


def check_render_mode(render_mode, modes):
    """Check an env's ``render_mode`` argument: None or one of ``modes``; "human" needs matplotlib (checked now).

    :param render_mode: the argument.
    :param modes: the env's ``metadata["render_modes"]``.
    :raises ImportError: for "human" without matplotlib (naming the extra).
    :raises ValueError: for any other value outside ``modes``.
    """
    if render_mode == "human":
        require_matplotlib("render_mode='human'")
    if render_mode not in (None, *modes):
        raise invalid("render_mode", render_mode, f"{list(modes)} or None")


class FrameRenderer:
    def __init__(self, fps):
        self.fps = fps
        self._fig = None
        self._im = None

    def render(self, core, mode):
        """"rgb_array": the frame (H, W, 3) uint8; "human": draw it, return None."""
        if core.tissue is None:
            raise RuntimeError("render() before reset()")
        frame = core.frame()
        if mode == "rgb_array":
            return frame
        self.show(frame)
        return None

    def show(self, frame):
        """Draw in a matplotlib window; on a non-interactive backend (no
        display) it draws off-screen and returns at once."""
        import matplotlib
        import matplotlib.pyplot as plt

        if self._fig is None:
            self._fig, ax = plt.subplots(figsize=(4, 4.3))
            self._im = ax.imshow(frame)
            ax.set_axis_off()
        else:
            self._im.set_data(frame)
        self._fig.canvas.draw_idle()
        if not any(matplotlib.get_backend().lower().endswith(b) for b in _NON_INTERACTIVE):
            plt.pause(1.0 / self.fps)

    def close(self):
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None
