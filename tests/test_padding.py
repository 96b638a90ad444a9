"""Padding buckets: every count fits, little padding, few distinct sizes."""

from occjax.geometry.padding import bucket, frame_bucket, recording_bucket


def test_recording_bucket_fits_with_at_most_a_quarter_padding():
    sizes = [recording_bucket(n) for n in range(1, 5001)]
    assert all(b >= n for n, b in zip(range(1, 5001), sizes, strict=True))
    assert all(b1 >= b0 for b0, b1 in zip(sizes[:-1], sizes[1:], strict=True))  # monotone
    assert all(b <= 1.25 * n for n, b in zip(range(33, 5001), sizes[32:], strict=True))
    assert all(b % 8 == 0 for b in sizes)
    octave = {b for b in sizes if 256 < b <= 512}
    assert octave == {320, 384, 448, 512}  # four programs per doubling
    assert recording_bucket(150) == 160  # the paper-table3 recordings (a power of two: 256)
    assert recording_bucket(16) == 16 and recording_bucket(17) == 32


def test_power_of_two_buckets_unchanged():
    assert [bucket(n) for n in (1, 4, 5, 9)] == [4, 4, 8, 16]
    assert [frame_bucket(n) for n in (1, 17, 150, 256, 257)] == [16, 32, 256, 256, 512]
