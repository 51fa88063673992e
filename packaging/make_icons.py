"""Render the application icon from its one source, ``resources/icons/posemeter.svg``.

    python packaging/make_icons.py [OUTDIR]     # default: resources/icons

Writes ``posemeter-<N>.png`` for the freedesktop sizes (16 … 512 px, used by the Linux
desktop entry and the window icon), ``posemeter.ico`` (Windows: PNG-compressed entries
16 … 256 px) and ``posemeter.icns`` (macOS: PNG entries 16 … 512 px).  The PNGs are drawn
by Qt's SVG renderer (``QSvgRenderer``, antialiased); the ICO and ICNS containers are
written here byte by byte (both formats accept PNG payloads), so no image tool or Qt
image plugin is needed.  The outputs are committed; re-run after editing the SVG.
"""

from __future__ import annotations

import os
import struct
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SVG = ROOT / "resources" / "icons" / "posemeter.svg"
PNG_SIZES = (16, 24, 32, 48, 64, 128, 256, 512)
ICO_SIZES = (16, 24, 32, 48, 64, 128, 256)
#: ICNS element types holding PNG data, by pixel size (Apple's icns format)
ICNS_TYPES = {16: b"icp4", 32: b"icp5", 64: b"icp6", 128: b"ic07", 256: b"ic08", 512: b"ic09"}


def render_png(svg: Path, size: int) -> bytes:
    """The SVG drawn on a transparent ``size``×``size`` image, as PNG bytes."""
    from PySide6.QtCore import QBuffer, QByteArray, QIODevice
    from PySide6.QtGui import QGuiApplication, QImage, QPainter
    from PySide6.QtSvg import QSvgRenderer

    _app = QGuiApplication.instance() or QGuiApplication(["make_icons"])
    renderer = QSvgRenderer(str(svg))
    if not renderer.isValid():
        raise SystemExit(f"make_icons: {svg}: not a valid SVG")
    img = QImage(size, size, QImage.Format_ARGB32_Premultiplied)
    img.fill(0)
    p = QPainter(img)
    p.setRenderHint(QPainter.Antialiasing)
    p.setRenderHint(QPainter.SmoothPixmapTransform)
    renderer.render(p)
    p.end()
    data = QByteArray()
    buf = QBuffer(data)
    buf.open(QIODevice.WriteOnly)
    img.save(buf, "PNG")
    buf.close()
    return bytes(data)


def ico_bytes(pngs: dict[int, bytes]) -> bytes:
    """An ICO file whose images are PNG-compressed (valid since Windows Vista)."""
    sizes = sorted(pngs)
    header = struct.pack("<HHH", 0, 1, len(sizes))
    offset = 6 + 16 * len(sizes)
    entries, blobs = b"", b""
    for s in sizes:
        data = pngs[s]
        w = 0 if s >= 256 else s            # 0 means 256 in an ICONDIRENTRY
        entries += struct.pack("<BBBBHHII", w, w, 0, 0, 1, 32, len(data), offset)
        blobs += data
        offset += len(data)
    return header + entries + blobs


def icns_bytes(pngs: dict[int, bytes]) -> bytes:
    """An ICNS file: ``'icns'``, total length, then (type, length, PNG) elements."""
    body = b"".join(ICNS_TYPES[s] + struct.pack(">I", 8 + len(pngs[s])) + pngs[s]
                    for s in sorted(pngs) if s in ICNS_TYPES)
    return b"icns" + struct.pack(">I", 8 + len(body)) + body


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else SVG.parent
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    pngs = {s: render_png(SVG, s) for s in PNG_SIZES}
    for s, data in pngs.items():
        (out / f"posemeter-{s}.png").write_bytes(data)
    (out / "posemeter.ico").write_bytes(ico_bytes({s: pngs[s] for s in ICO_SIZES}))
    (out / "posemeter.icns").write_bytes(icns_bytes(pngs))
    print(f"make_icons: {len(pngs)} PNGs, posemeter.ico, posemeter.icns in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
