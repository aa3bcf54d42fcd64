"""The CCD and its ADC: from rendered irradiance to frames in DN (pure numpy)."""
