"""One window, one URL: the Rerun web viewer docked inside the viser page.

The control panel docks left, the Rerun viewer (an ``<iframe>`` of its loopback URL) docks
right, and viser's 3-D embedding scene stays between them; the user can resize, float or
minimize either dock. viser's own start-up banner is silenced so that the terminal shows
calibra's single URL line.
"""

from __future__ import annotations

import contextlib
import html
import io
from typing import Any

__all__ = ["PANEL_WIDTH_PX", "VIEWER_WIDTH_PX", "embed_viewer", "quiet_viser_server"]

PANEL_WIDTH_PX = 460
VIEWER_WIDTH_PX = 820


def quiet_viser_server(**kwargs: Any) -> Any:
    """``viser.ViserServer(**kwargs)`` without its banner (``verbose=False`` keeps printing it).

    The banner is written with ``rich.print`` to ``sys.stdout`` while the server starts; that
    stream is redirected for the duration of the constructor only.
    """
    import viser

    with contextlib.redirect_stdout(io.StringIO()):
        return viser.ViserServer(verbose=False, **kwargs)


def viewer_iframe_html(viewer_url: str) -> str:
    """HTML of the docked viewer: the iframe, and a link that opens it in its own tab."""
    url = html.escape(viewer_url, quote=True)
    return (
        f"<iframe id='calibra-rerun-frame' src='{url}' title='Rerun viewer' "
        "style='width:100%;height:calc(100vh - 96px);border:0;display:block' "
        "allow='fullscreen'></iframe>"
        f"<p style='font-size:0.8em;margin:2px 0'><a id='calibra-rerun-tab-link' href='{url}' "
        "target='_blank' rel='noopener'>open the Rerun view in its own tab ↗</a></p>"
    )


def embed_viewer(server: Any, viewer_url: str) -> Any:
    """Dock the control panel left and the Rerun viewer right in ``server``'s page.

    Returns
    -------
    viser PanelHandle
        The viewer's dock.
    """
    gui = server.gui
    main = gui.main_panel
    main.dock_left()
    main.set_width(PANEL_WIDTH_PX)
    dock = gui.add_panel()
    with dock.add_tab("Rerun view"):
        gui.add_html(viewer_iframe_html(viewer_url))
    dock.dock_right()
    dock.set_width(VIEWER_WIDTH_PX)
    return dock
