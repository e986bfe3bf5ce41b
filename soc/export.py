"""Exports of the register map: Markdown, JSON, a C header and CMSIS-SVD."""

import json
import xml.etree.ElementTree as ET

from .regmap import ID_WORD, VERSION


__all__ = ["FORMATS", "export", "to_markdown", "to_json", "to_c_header", "to_svd"]


PREFIX = "DTOA"


def _ring_registers(rm):
    """The words of a record, as pseudo-registers relative to a record's start."""
    return [(name, 4 * w) for w, name in enumerate(rm.record.word_names())]


def _word_doc(name):
    """What a record word holds, by its name."""
    docs = {"SEQ": "sequence number of the record", "FLAGS": "flags, below",
            "T_FIRST": "timestamp of the first arrival, cycles"}
    if name in docs:
        return docs[name]
    if name.startswith("DELAY"):
        return "arrival of channel " + name[5:] + ", cycles, signed, later minus reference"
    if name.startswith("PULSES"):
        return "pulse counts, 8 bits per channel"
    if name.startswith("PAD"):
        return "0"
    if name.startswith("EDGES"):
        channel, pulse = name[5:].split("_")
        return (f"pulse {pulse} of channel {channel}: its rising and falling edges, below (0 from the "
                f"channel's count on)")
    if name.startswith("CENTRE"):
        return f"channel {name[6:]}'s centre word, below"
    raise ValueError(f"no description of record word {name!r}")


def _field_tables(rm):
    """The record's field tables: (title, fields) for FLAGS and, with edges, the edge and
    centre words."""
    tables = [("FLAGS", rm.record.FLAG_FIELDS)]
    if rm.record.edge_pulses:
        tables += [("EDGES", rm.record.EDGE_FIELDS), ("CENTRE", rm.record.CENTRE_FIELDS)]
    return tables


def to_markdown(rm):
    p = rm.params
    lines = [
        f"# DTOA peripheral register map v{VERSION[0]}.{VERSION[1]}",
        "",
        f"{p.channels} channels, {p.clk_freq:g} Hz clock, ring of {rm.ring_depth} records "
        f"of {rm.record.stride * 4} bytes at {rm.RING_BASE:#06x}. Wishbone B4 classic, 32-bit, "
        "byte addresses below.",
        "",
        "- **Timing.** An access is *taken* in the first cycle in which CYC and STB are high and no "
        "access was taken in the four cycles before; it is answered, ACK or ERR for one cycle, on "
        "the fourth cycle after the one in which it was taken. Back to back (the next STB on the "
        "cycle after the answer) every access is taken in the cycle its STB is first seen, "
        "five cycles an access. An abandoned access holds its five cycles too: after one taken "
        "in cycle t, an access whose STB is first seen in cycle s is taken in max(s, t + 5) and "
        "answered in max(s, t + 5) + 4 (dropped after one cycle, the next STB seen at t + 2 is "
        "answered on the seventh cycle after it; after two, on the sixth; after three, on the fifth).",
        "- **Abandoned.** An access whose CYC or STB is low in one of the three cycles after the one "
        "in which it was taken is abandoned: no effect, no answer. CYC and STB in the answer's own "
        "cycle do not matter: an access held until then is answered and has its effect.",
        "- **Byte select.** A write with SEL other than 0b1111 is refused with ERR; a read ignores "
        "SEL and returns the whole word.",
        "- **Writes.** A register of one field takes the whole word: bits above the field must be 0, "
        "else ERR. In a register of several fields (CTRL, STATUS) the reserved bits are ignored, and "
        "so are the read-only fields (STATUS's FILL, OPEN, GUARDING): ACK, no effect; STATUS's RW1C "
        "bits written 1 are cleared.",
        f"- **ACK commits.** Writing s to ACK is refused with ERR, ACK keeping its value, if s is "
        "ahead of SEQ: (SEQ - s) mod 2^32 >= 2^31. It is answered ERR but taken, ACK then reading s, "
        "if record s was overwritten since (counted in OVERFLOWS).",
        f"- **Ring.** RING.STRIDE is in bytes (the record's {rm.record.words} words rounded up to a "
        f"power of two, {rm.record.stride}, times 4); the words of a slot past the record's last are "
        "never written and read 0.",
        "- **Channels not registered** (FLAGS.VALID bit 0: missing, or heard only before the "
        "trigger, which is not a measure's; a rejected arrival is not registered either): their "
        "DELAY means nothing (read VALID first); their PULSES"
        + (", CENTRE and EDGES" if rm.record.edge_pulses else "") + " read 0.",
        *(["- **EDGES.** Channel k's EDGES words from its CENTRE.COUNT on (the pulses timed, at most "
           f"{rm.record.edge_pulses}; not PULSES, the pulses counted) read 0. In a record flagged "
           "INCOMPLETE (the guard ran out before the burst ended) edge words below COUNT may read 0 "
           "too: their sum then differs from CENTRE.SUM, which stays right."] if rm.record.edge_pulses else []),
        "",
        "| address | register | field | bits | access | reset | description |",
        "|---|---|---|---|---|---|---|",
    ]
    for reg in rm.registers:
        for f in reg.fields:
            bits = f"[{f.offset + f.width - 1}:{f.offset}]" if f.width > 1 else f"[{f.offset}]"
            rng = ""
            if f.access.value == "rw" and (f.minimum, f.maximum) != (0, (1 << f.width) - 1):
                rng = f" (accepted: {f.minimum}..{f.maximum}; other values are refused with ERR)"
            elif f.access.value == "rw" and f.width > 1 and reg.name != "ACK":
                rng = f" (accepted: {f.minimum}..{f.maximum}, the whole field)"
            lines.append(f"| {reg.address:#06x} | {reg.name} | {f.name} | {bits} | {f.access.value.upper()} "
                         f"| {f.reset:#x} | {f.doc}{rng} |")
    lines += ["", f"## Record (slot s % {rm.ring_depth} at RING_BASE + slot × {rm.record.stride * 4})", "",
              "| offset | word | description |", "|---|---|---|"]
    for name, offset in _ring_registers(rm):
        lines.append(f"| {offset:#04x} | {name} | {_word_doc(name)} |")
    for title, fields in _field_tables(rm):
        lines += ["", f"| {title} bits | name | meaning |", "|---|---|---|"]
        for name, (offset, width, doc) in fields.items():
            bits = f"[{offset + width - 1}:{offset}]" if width > 1 else f"[{offset}]"
            lines.append(f"| {bits} | {name} | {doc} |")
    return "\n".join(lines) + "\n"


def to_json(rm):
    p = rm.params
    doc = {
        "id": ID_WORD, "version": list(VERSION),
        "params": {"channels": p.channels, "clk_freq": p.clk_freq, "timestamp_width": p.timestamp_width,
                   "window_width": p.window_width, "period_width": p.period_width, "pulse_width": p.pulse_width},
        "registers": [
            {"name": reg.name, "address": reg.address, "reset": reg.reset, "access": reg.access,
             "description": reg.doc,
             "fields": [{"name": f.name, "offset": f.offset, "width": f.width, "access": f.access.value,
                         "reset": f.reset, "minimum": f.minimum, "maximum": f.maximum, "description": f.doc}
                        for f in reg.fields]}
            for reg in rm.registers],
        "ring": {"base": rm.RING_BASE, "depth": rm.ring_depth, "stride": rm.record.stride * 4,
                 "words": {name: offset for name, offset in _ring_registers(rm)},
                 "flags": {name: {"offset": o, "width": w, "description": d}
                           for name, (o, w, d) in rm.record.FLAG_FIELDS.items()},
                 **{title.lower() + "_fields": {name: {"offset": o, "width": w, "description": d}
                                               for name, (o, w, d) in fields.items()}
                    for title, fields in _field_tables(rm)[1:]}},
    }
    return json.dumps(doc, indent=2) + "\n"


def to_c_header(rm):
    guard = f"{PREFIX}_REGS_H"
    out = [f"/* DTOA peripheral register map v{VERSION[0]}.{VERSION[1]}; generated by build.py regmap. */",
           f"#ifndef {guard}", f"#define {guard}", "", "#include <stdint.h>", "",
           f"#define {PREFIX}_CFG_ID_WORD 0x{ID_WORD:08X}u",
           f"#define {PREFIX}_CFG_CHANNELS {rm.params.channels}u",
           f"#define {PREFIX}_CFG_CLK_FREQ_HZ {round(rm.params.clk_freq)}u",
           f"#define {PREFIX}_CFG_RING_BASE 0x{rm.RING_BASE:04X}u",
           f"#define {PREFIX}_CFG_RING_DEPTH {rm.ring_depth}u",
           f"#define {PREFIX}_CFG_RECORD_STRIDE {rm.record.stride * 4}u", "",
           "/* Register byte addresses are DTOA_<REGISTER>_ADDR; fields DTOA_<REGISTER>_<FIELD>_SHIFT/_MASK. */", ""]
    for reg in rm.registers:
        out.append(f"/* {reg.name}: {reg.doc} */")
        out.append(f"#define {PREFIX}_{reg.name}_ADDR 0x{reg.address:04X}u")
        out.append(f"#define {PREFIX}_{reg.name}_RESET 0x{reg.reset:08X}u")
        for f in reg.fields:
            stem = f"{PREFIX}_{reg.name}_{f.name}"
            out.append(f"#define {stem}_SHIFT {f.offset}u")
            out.append(f"#define {stem}_MASK 0x{f.mask:08X}u")
        out.append("")
    for name, offset in _ring_registers(rm):
        out.append(f"#define {PREFIX}_REC_{name} 0x{offset:02X}u")
    for title, fields in _field_tables(rm):
        stem = "FLAG" if title == "FLAGS" else title
        for name, (offset, width, _) in fields.items():
            mask = ((1 << width) - 1) << offset
            out.append(f"#define {PREFIX}_{stem}_{name}_SHIFT {offset}u")
            out.append(f"#define {PREFIX}_{stem}_{name}_MASK 0x{mask:08X}u")
    out += ["",
            "/* Byte address of word `word` of the record with sequence number `seq`. */",
            f"static inline uint32_t {PREFIX.lower()}_record_address(uint32_t seq, uint32_t word)",
            "{",
            f"    return {PREFIX}_CFG_RING_BASE + (seq % {PREFIX}_CFG_RING_DEPTH) * {PREFIX}_CFG_RECORD_STRIDE + 4u * word;",
            "}", "", f"#endif /* {guard} */", ""]
    return "\n".join(out)


def _children(parent, tag, **texts):
    """A child element ``tag`` of ``parent`` with one text sub-element per keyword."""
    node = ET.SubElement(parent, tag)
    for name, text in texts.items():
        ET.SubElement(node, name).text = str(text)
    return node


def to_svd(rm):
    access = {"r": "read-only", "rw": "read-write", "rw1c": "read-write", "w": "write-only"}
    dev = ET.Element("device", {"schemaVersion": "1.3"})
    ET.SubElement(dev, "name").text = "DTOA"
    ET.SubElement(dev, "version").text = f"{VERSION[0]}.{VERSION[1]}"
    ET.SubElement(dev, "description").text = "Ultrasonic DTOA capture peripheral"
    ET.SubElement(dev, "addressUnitBits").text = "8"
    ET.SubElement(dev, "width").text = "32"
    ET.SubElement(dev, "size").text = "32"
    peripherals = ET.SubElement(dev, "peripherals")
    per = ET.SubElement(peripherals, "peripheral")
    ET.SubElement(per, "name").text = "DTOA"
    ET.SubElement(per, "baseAddress").text = "0x00000000"
    block = ET.SubElement(per, "addressBlock")
    ET.SubElement(block, "offset").text = "0x0"
    ET.SubElement(block, "size").text = hex(rm.RING_BASE + rm.ring_bytes)
    ET.SubElement(block, "usage").text = "registers"
    regs = ET.SubElement(per, "registers")
    for reg in rm.registers:
        r = _children(regs, "register", name=reg.name, description=reg.doc,
                      addressOffset=hex(reg.address), resetValue=hex(reg.reset))
        fields = ET.SubElement(r, "fields")
        for f in reg.fields:
            fe = _children(fields, "field", name=f.name, description=f.doc, bitOffset=f.offset,
                           bitWidth=f.width, access=access[f.access.value])
            if f.access.value == "rw1c":
                ET.SubElement(fe, "modifiedWriteValues").text = "oneToClear"
    cluster = _children(regs, "cluster", dim=rm.ring_depth, dimIncrement=hex(rm.record.stride * 4),
                        name="RECORD[%s]", description="measure ring; record with sequence s in slot s % depth",
                        addressOffset=hex(rm.RING_BASE))
    for name, offset in _ring_registers(rm):
        r = _children(cluster, "register", name=name, description=f"record word {name}",
                      addressOffset=hex(offset), access="read-only")
        if name == "FLAGS":
            fields = ET.SubElement(r, "fields")
            for fname, (o, w, d) in rm.record.FLAG_FIELDS.items():
                _children(fields, "field", name=fname, description=d, bitOffset=o, bitWidth=w)
    ET.indent(dev)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(dev, encoding="unicode") + "\n"


FORMATS = {"md": to_markdown, "json": to_json, "c": to_c_header, "svd": to_svd}


def export(rm, fmt):
    """The register map ``rm`` in format ``fmt`` (one of ``FORMATS``)."""
    if fmt not in FORMATS:
        raise ValueError(f"register-map format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    return FORMATS[fmt](rm)
