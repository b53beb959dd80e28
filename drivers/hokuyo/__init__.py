"""Hokuyo laser scanners over SCIP 2.0 (UTM-30LX, URG-04LX): codec, driver, emulator."""
