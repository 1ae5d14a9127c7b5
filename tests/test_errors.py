from loc2d import Loc2dError
from loc2d.errors import InputError, LogFormatError, MapFormatError


def test_hierarchy_has_one_root() -> None:
    for cls in (InputError, LogFormatError, MapFormatError):
        assert issubclass(cls, Loc2dError)


def test_log_format_error_names_file_line_field() -> None:
    e = LogFormatError("a.log", 3, "x", "bad")
    assert str(e) == "a.log:3: field 'x': bad"
    assert (e.path, e.line, e.field) == ("a.log", 3, "x")
    assert str(LogFormatError("a.log", None, None, "not a log")) == "a.log: not a log"
