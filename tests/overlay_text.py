"""Reading the text of MuJoCo's overlays back from a screenshot (a test helper).

MuJoCo draws overlay text in a bitmap font: each character is a cell of ``charWidth[c]`` × ``charHeight`` pixels,
each pixel either the text's flat colour or untouched, the cells side by side with no gap (a space is an empty
cell). So a line of text is read exactly by tiling it with the font's cells from the left. The cells are taken
from MuJoCo itself: each printable character drawn offscreen (``mjr_text``) with the same font scale as the
window's and read back. Characters whose cells are the same pixels read as one of them (:meth:`same_glyphs`).

Tesseract, tried first, misread this 1-pixel-stroke font's key names (F8 as "F&", F11 as "Fit", 0 as 9).
"""

from __future__ import annotations

import re

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.render.offscreen import Offscreen

#: The grey of a two-column overlay's left column and the white of its right one (``mjr_overlay``: 0.7 and 1).
TEXT_GREYS = (178, 255)
#: Where two columns of an overlay, or two overlays, meet on a line.
FIELD = " | "


def text_pixels(image: NDArray[np.integer]) -> NDArray[np.bool_]:
    """Mask of the overlay text's pixels in an RGB image: exactly one of :data:`TEXT_GREYS`."""
    r, g, b = (image[..., k].astype(np.int16) for k in range(3))
    return (r == g) & (g == b) & np.isin(r, TEXT_GREYS)


class OverlayReader:
    """Reads lines of MuJoCo overlay text, in the font of ``font_scale``, from a mask of text pixels."""

    def __init__(self, font_scale: int = mujoco.mjtFontScale.mjFONTSCALE_100) -> None:
        model = mujoco.MjModel.from_xml_string("<mujoco/>")
        size = 128
        offscreen = Offscreen(model, size, size)
        context = mujoco.MjrContext(model, font_scale)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, context)
        self.height = int(context.charHeight)
        self.space = int(context.charWidth[ord(" ")])
        #: (cell width, cell pixels) → character
        self.cells: dict[tuple[int, bytes], str] = {}
        self.alias: dict[str, str] = {" ": " "}
        rect = mujoco.MjrRect(0, 0, size, size)
        rgb = np.zeros((size, size, 3), dtype=np.uint8)
        x0 = y0 = 16
        tops: list[int] = []  # the first row with ink in each cell
        for code in range(33, 127):
            char, width = chr(code), int(context.charWidth[code])
            mujoco.mjr_rectangle(rect, 0, 0, 0, 1)  # also makes the whole buffer the viewport
            mujoco.mjr_text(mujoco.mjtFont.mjFONT_NORMAL, char, context, (x0 + 0.5) / size, (y0 + 0.5) / size, 1, 1, 1)
            mujoco.mjr_readPixels(rgb, None, rect, context)
            ink = np.flipud((rgb == 255).all(axis=2))  # top row first
            top = size - y0 - self.height
            cell = ink[top : top + self.height, x0 : x0 + width]
            assert ink.sum() == cell.sum() > 0, f"{char!r} is drawn outside its cell"
            key = (width, np.ascontiguousarray(cell).tobytes())
            self.alias[char] = self.cells.setdefault(key, char)
            tops.append(int(np.flatnonzero(cell.any(axis=1))[0]))
        self.widths = sorted({width for width, _ in self.cells}, reverse=True)
        # a line's cells start this far above its first ink row, most often first (capitals, ascenders)
        usual = max(set(tops), key=tops.count)
        self.offsets = sorted(range(self.height), key=lambda offset: (abs(offset - usual), offset))
        self.widest = self.widths[0]
        context.free()
        offscreen.close()

    def same_glyphs(self, text: str) -> str:
        """``text`` as this reader reads it: each character as the one whose cell it shares (``l`` as ``I``)."""
        return "".join(self.alias.get(char, char) for char in text)

    def _glyph(self, band: NDArray[np.bool_], x: int) -> tuple[str, int] | None:
        """The character whose cell is exactly ``band``'s pixels from column ``x`` on (the widest such), and
        its width; None if none is."""
        for width in self.widths:
            if x + width <= band.shape[1]:
                char = self.cells.get((width, np.ascontiguousarray(band[:, x : x + width]).tobytes()))
                if char is not None:
                    return char, width
        return None

    def _line(self, band: NDArray[np.bool_]) -> tuple[str, int]:
        """(text, pixels explained) of one line whose cells are ``band``'s rows; the columns of overlays that
        do not continue the tiling are joined by :data:`FIELD`, an unreadable column is read as ``?``."""
        ink_columns = np.flatnonzero(band.any(axis=0))
        text: list[str] = []
        explained = 0
        x, tiled = 0, False
        end = 0  # where the last character's cell ends: a new run starts there or later
        while True:
            ahead = ink_columns[ink_columns >= x]
            if ahead.size == 0:
                break
            glyph = self._glyph(band, x) if tiled else None
            if glyph is None and tiled and not band[:, x : x + self.space].any():
                text.append(" ")
                x += self.space
                continue
            if glyph is None:  # a new run of text: its first cell starts at most a cell before its first ink
                first = int(ahead[0])
                for start in range(max(end, first - self.widest + 1), first + 1):
                    glyph = self._glyph(band, start)
                    if glyph is not None:
                        x = start
                        break
                if text and text[-1] != FIELD:
                    text.append(FIELD)
            if glyph is None:
                text.append("?")
                x = end = int(ahead[0]) + 1
                tiled = False
                continue
            char, width = glyph
            text.append(char)
            explained += int(band[:, x : x + width].sum())
            x = end = x + width
            tiled = True
        fields = []  # two spaces in a row: a gap between columns that happened to tile
        for run in "".join(text).split(FIELD):
            fields += [field.strip() for field in re.split(" {2,}", run) if field.strip()]
        return FIELD.join(fields), explained

    def lines(self, ink: NDArray[np.bool_]) -> list[str]:
        """The text lines in ``ink`` (a mask of text pixels, top row first), top to bottom."""
        rows = np.flatnonzero(ink.any(axis=1))
        found: list[str] = []
        y = 0
        while True:
            ahead = rows[rows >= y]
            if ahead.size == 0:
                return found
            first = int(ahead[0])
            # the line's cells start at most a cell above its first ink row: take the start that reads every
            # pixel of the band, else the one that reads most
            best = ("", 0, first + 1)
            for top in (first - offset for offset in self.offsets if first >= offset):
                band = ink[top : top + self.height]
                if band.shape[0] == self.height:
                    text, explained = self._line(band)
                    if explained > best[1]:
                        best = (text, explained, top + self.height)
                    if explained == band.sum():
                        break
            text, explained, end = best
            if explained > 0:
                found.append(text)
                y = end
            else:
                y = first + 1
