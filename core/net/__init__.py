"""The WIMU network: base-station protocol, serial reader, frame assembly."""
