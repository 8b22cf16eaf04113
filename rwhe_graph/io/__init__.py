"""Files in and out: dataset readers, images, writers, atomic outputs, signals."""
