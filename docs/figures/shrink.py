"""Make the small PNGs of docs/figures.md from full-size figures (PIL, which matplotlib needs).

    python docs/figures/shrink.py SOURCE.png NAME [WIDTH]

writes docs/figures/NAME.png: SOURCE scaled to WIDTH pixels (default 900) and
reduced to a 256-colour palette, tens of kB.
"""

import sys
from pathlib import Path

from PIL import Image


def shrink(source: str, name: str, width: int = 900) -> Path:
    """``source`` scaled to ``width`` pixels and a 256-colour palette, as ``<here>/<name>.png``."""
    img = Image.open(source).convert("RGB")
    if img.width > width:
        img = img.resize((width, round(img.height * width / img.width)), Image.LANCZOS)
    out = Path(__file__).with_name(f"{name}.png")
    img.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(out, optimize=True)
    return out


if __name__ == "__main__":
    path = shrink(sys.argv[1], sys.argv[2], *(int(a) for a in sys.argv[3:4]))
    print(path, path.stat().st_size // 1024, "kB")
