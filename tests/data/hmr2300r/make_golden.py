#!/usr/bin/env python3
"""Writes the HMR2300R golden streams and their expected decodings, from the datasheet alone
(independently of the C++ codec): binary frames are XH XL YH YL ZH ZL CR, two's complement, high
byte first; ASCII samples are sign, two digits, comma, three digits, two spaces per axis, then CR;
15,000 counts = 1 gauss. Run it to regenerate; the outputs are checked in.

binary.bin  command replies before the stream, datasheet values (0x7530 = +2 G, 0xE2B4 = -0.5 G,
            0x8AD0 = -2 G), data bytes equal to 0x0D, a torn frame, garbage, and a reply in mid-stream
ascii.bin   every ASCII variant the datasheet leaves open (+ or space, leading zeros or spaces),
            replies, a torn line and garbage
*.csv       x_counts,y_counts,z_counts,x_gauss,y_gauss,z_gauss: one row per sample a correct
            decoder must give, in order
"""
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))
CR = b"\r"


def frame(x, y, z):
    return struct.pack(">hhh", x, y, z) + CR


def write(name, stream, samples):
    with open(os.path.join(HERE, name + ".bin"), "wb") as f:
        f.write(stream)
    with open(os.path.join(HERE, name + ".csv"), "w") as f:
        f.write("x_counts,y_counts,z_counts,x_gauss,y_gauss,z_gauss\n")
        for x, y, z in samples:
            f.write("%d,%d,%d,%.6f,%.6f,%.6f\n" % (x, y, z, x / 15000, y / 15000, z / 15000))


def binary():
    out, expect = b"", []
    # What a configuration leaves before the stream: replies that end in CR, one of them 7 bytes
    # back from the first frame ("\rOK\rOK\r"), so text can line up with the frames' rhythm.
    out += b"OK\rBINARY ON\rOK\rOK\r"  # the datasheet's "BINARY_ON¬": its "_" is a space

    def sample(x, y, z):
        nonlocal out
        out += frame(x, y, z)
        expect.append((x, y, z))

    for i in range(6):
        sample(3000 + i, -1500 - i, 6750 + i)
    sample(30000, -7500, -30000)  # 0x7530, 0xE2B4, 0x8AD0: +2 G, -0.5 G, -2 G
    sample(0x0D0D, 0x000D, 0x0D00)  # data bytes equal to CR
    sample(-13, 0x0D0D, 13)  # 0xFFF3, 0x0D0D, 0x000D
    for i in range(4):
        sample(1200 + i, 2400 - i, -3600 + i)
    out += frame(1111, 2222, 3333)[:5]  # torn: the last two bytes never arrived
    out += b"\x01\x02\x03\x04\x05"  # line noise
    for i in range(5):
        sample(-2000 - i, 4000 + i, 100 + i)
    out += b"OK\r"  # a reply in mid-stream
    for i in range(5):
        sample(5000 + i, -5000 - i, 2500 + i)
    write("binary", out, expect)


def ascii_line(x, y, z, plus="+", pad="0"):
    def axis(v):
        sign = "-" if v < 0 else plus
        a = abs(v)
        hi, lo = a // 1000, a % 1000
        head = ("%2d" % hi).replace(" ", pad) if pad != "0" else "%02d" % hi
        return "%s%s,%03d  " % (sign, head, lo)

    return (axis(x) + axis(y) + axis(z)).encode() + CR


def ascii_stream():
    out, expect = b"ASCII ON\rOK\r", []

    def sample(x, y, z, **kw):
        nonlocal out
        out += ascii_line(x, y, z, **kw)
        expect.append((x, y, z))

    sample(2456, -1234, 234)
    sample(2456, 1234, 234, plus=" ")  # a space for +
    sample(2456, -1234, 234, pad=" ")  # leading zeros sent as spaces: "+ 2,456"
    sample(0, 30000, -30000)
    out += b"+02,45"  # torn: the rest of the line never came
    out += CR
    out += b"\x01\x02zz\r"  # garbage
    sample(1500, -750, 4500)  # +0.1 G, -0.05 G, +0.3 G
    out += b"OK\r"
    sample(-7500, 15000, 999, plus=" ", pad=" ")
    write("ascii", out, expect)


if __name__ == "__main__":
    binary()
    ascii_stream()
