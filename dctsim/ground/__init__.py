"""The ground floor of dctsim: what every package stands on and nothing stands under — every error class,
bounded input files and TOML reading, atomic writes and the output lock, and the lifetime of the processes
a run starts. Imports only the standard library."""
