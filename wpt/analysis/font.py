"""Bitmap fonts for the labels drawn into the reports' images (numpy only, no matplotlib).

:data:`LABELS` (5 x 9, rows 0-6 above the baseline, 7-8 descenders; lower-case letters, digits and
a little punctuation, drawn by hand) writes the row and column labels of the contact sheets
(:mod:`wpt.analysis.sheet`); :data:`DIGITS` (3 x 5: digits, ``.+-%e``) the numbers beside the
colour bars of :mod:`wpt.analysis.compare`'s heatmaps. Glyphs are written as rows of ``#`` (ink)
and ``.`` separated by spaces, top row first; missing rows are blank.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_LABEL_GLYPHS = {
    "a": "..... ..... .###. ....# .#### #...# .####",
    "b": "#.... #.... ####. #...# #...# #...# ####.",
    "c": "..... ..... .###. #.... #.... #.... .###.",
    "d": "....# ....# .#### #...# #...# #...# .####",
    "e": "..... ..... .###. #...# ##### #.... .###.",
    "f": "..##. .#... ####. .#... .#... .#... .#...",
    "g": "..... ..... .#### #...# #...# #...# .#### ....# .###.",
    "h": "#.... #.... ####. #...# #...# #...# #...#",
    "i": "..#.. ..... .##.. ..#.. ..#.. ..#.. .###.",
    "j": "...#. ..... ..##. ...#. ...#. ...#. ...#. #..#. .##..",
    "k": "#.... #.... #..#. #.#.. ##... #.#.. #..#.",
    "l": ".##.. ..#.. ..#.. ..#.. ..#.. ..#.. .###.",
    "m": "..... ..... ##.#. #.#.# #.#.# #.#.# #.#.#",
    "n": "..... ..... ####. #...# #...# #...# #...#",
    "o": "..... ..... .###. #...# #...# #...# .###.",
    "p": "..... ..... ####. #...# #...# #...# ####. #.... #....",
    "q": "..... ..... .#### #...# #...# #...# .#### ....# ....#",
    "r": "..... ..... #.##. ##..# #.... #.... #....",
    "s": "..... ..... .#### #.... .###. ....# ####.",
    "t": ".#... .#... ####. .#... .#... .#..# ..##.",
    "u": "..... ..... #...# #...# #...# #..## .##.#",
    "v": "..... ..... #...# #...# #...# .#.#. ..#..",
    "w": "..... ..... #...# #...# #.#.# #.#.# .#.#.",
    "x": "..... ..... #...# .#.#. ..#.. .#.#. #...#",
    "y": "..... ..... #...# #...# #...# #...# .#### ....# .###.",
    "z": "..... ..... ##### ...#. ..#.. .#... #####",
    "0": ".###. #...# #..## #.#.# ##..# #...# .###.",
    "1": "..#.. .##.. ..#.. ..#.. ..#.. ..#.. .###.",
    "2": ".###. #...# ....# ...#. ..#.. .#... #####",
    "3": "####. ....# ....# .###. ....# ....# ####.",
    "4": "...#. ..##. .#.#. #..#. ##### ...#. ...#.",
    "5": "##### #.... ####. ....# ....# #...# .###.",
    "6": "..##. .#... #.... ####. #...# #...# .###.",
    "7": "##### ....# ...#. ..#.. .#... .#... .#...",
    "8": ".###. #...# #...# .###. #...# #...# .###.",
    "9": ".###. #...# #...# .#### ....# ...#. .##..",
    ".": "..... ..... ..... ..... ..... .##.. .##..",
    ",": "..... ..... ..... ..... ..... ..##. ..#.. .#...",
    ":": "..... ..... .##.. .##.. ..... .##.. .##..",
    "_": "..... ..... ..... ..... ..... ..... ..... #####",
    "-": "..... ..... ..... ..... .###. ..... .....",
    "+": "..... ..... ..#.. ..#.. ##### ..#.. ..#..",
    "=": "..... ..... ..... ##### ..... ##### .....",
    "(": "...#. ..#.. .#... .#... .#... ..#.. ...#.",
    ")": ".#... ..#.. ...#. ...#. ...#. ..#.. .#...",
    "?": ".###. #...# ....# ...#. ..#.. ..... ..#..",
    " ": "",
}

_DIGIT_GLYPHS = {
    "0": "### #.# #.# #.# ###",
    "1": ".#. ##. .#. .#. ###",
    "2": "### ..# ### #.. ###",
    "3": "### ..# ### ..# ###",
    "4": "#.# #.# ### ..# ..#",
    "5": "### #.. ### ..# ###",
    "6": "### #.. ### #.# ###",
    "7": "### ..# ..# ..# ..#",
    "8": "### #.# ### #.# ###",
    "9": "### #.# ### ..# ###",
    ".": "... ... ... ... .#.",
    "+": "... .#. ### .#. ...",
    "-": "... ... ### ... ...",
    "%": "#.# ..# .#. #.. #.#",
    "e": ".#. #.# ### #.. .##",
    " ": "",
}


@dataclass(frozen=True)
class Font:
    """A fixed-width bitmap font: ``glyphs`` maps a character to its (height, width) bool mask;
    characters advance by ``advance`` pixels; text is lower-cased and unknown characters draw
    ``fallback``."""

    glyphs: dict[str, np.ndarray]
    width: int
    height: int
    advance: int
    fallback: str

    def text_width(self, text: str, scale: int = 1) -> int:
        """Width in pixels of ``text`` at ``scale`` (no gap after the last glyph; at least ``scale``)."""
        return max(self.advance * len(str(text)) - (self.advance - self.width), 1) * scale

    def mask(self, text: str, scale: int = 1) -> np.ndarray:
        """A boolean (height s, :meth:`text_width`) mask of ``text`` at scale s."""
        text = str(text).lower()
        m = np.zeros((self.height, self.text_width(text)), dtype=bool)
        for i, ch in enumerate(text):
            m[:, self.advance * i:self.advance * i + self.width] = self.glyphs.get(ch, self.glyphs[self.fallback])
        return np.kron(m, np.ones((scale, scale), dtype=bool)) if scale > 1 else m

    def draw(self, canvas: np.ndarray, text: str, x: int, y: int, colour, scale: int = 1) -> None:
        """Paint ``text`` into an (H, W, 3) image with its top-left corner at column x, row y (clipped)."""
        m = self.mask(text, scale)
        h, w = m.shape
        x0, y0 = max(x, 0), max(y, 0)
        x1, y1 = min(x + w, canvas.shape[1]), min(y + h, canvas.shape[0])
        if x1 <= x0 or y1 <= y0:
            return
        canvas[y0:y1, x0:x1][m[y0 - y:y1 - y, x0 - x:x1 - x]] = colour


def _font(table: dict[str, str], width: int, height: int, fallback: str) -> Font:
    glyphs = {}
    for ch, rows in table.items():
        g = np.zeros((height, width), dtype=bool)
        for i, row in enumerate(rows.split()):
            g[i] = [c == "#" for c in row]
        glyphs[ch] = g
    return Font(glyphs, width, height, width + 1, fallback)


#: The contact sheets' labels: 5 x 9 glyphs, 6 px apart.
LABELS = _font(_LABEL_GLYPHS, 5, 9, "?")
#: The colour bars' numbers: 3 x 5 glyphs, 4 px apart; unknown characters are blank.
DIGITS = _font(_DIGIT_GLYPHS, 3, 5, " ")
