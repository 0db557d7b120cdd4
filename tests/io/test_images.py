"""quacamfm.io.images: image sizes from headers and RGB decode, EXIF orientation applied."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from quacamfm.io.images import load_rgb, read_image_hw


def test_read_image_hw(tmp_path):
    Image.fromarray(np.zeros((5, 7, 3), dtype=np.uint8)).save(tmp_path / "a.png")
    assert read_image_hw(tmp_path / "a.png") == (5, 7)
    # EXIF orientations that rotate by 90 degrees swap H and W, as load_rgb does
    for orientation, want in ((1, (5, 7)), (3, (5, 7)), (6, (7, 5)), (8, (7, 5))):
        im = Image.fromarray(np.zeros((5, 7, 3), dtype=np.uint8))
        exif = im.getexif()
        exif[0x0112] = orientation
        im.save(tmp_path / f"o{orientation}.jpg", exif=exif)
        assert read_image_hw(tmp_path / f"o{orientation}.jpg") == want
        img, original_hw = load_rgb(tmp_path / f"o{orientation}.jpg")
        assert original_hw == want == (img.height, img.width)
    (tmp_path / "junk.png").write_bytes(b"not an image")
    with pytest.raises(ValueError, match="junk.png"):
        read_image_hw(tmp_path / "junk.png")
    with pytest.raises(FileNotFoundError, match="gone.png"):
        read_image_hw(tmp_path / "gone.png")
