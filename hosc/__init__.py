"""hosc: hybrid operational space control (Hutter et al., RSS 2012) for StarlETH in Drake."""

__version__ = "0.1.0"
