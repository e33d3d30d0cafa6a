"""Signal path between the computer and the chip: spike encoding, decoding, filters, transport."""
