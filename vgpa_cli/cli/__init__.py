"""The `vgpa` command line: the Typer app and one module per command group, each thin (parse,
call a library function, print). The top of the house: it may import any folder."""
