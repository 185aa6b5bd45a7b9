import inspect

from tea.core.digest import key_hasher, key_of, source_version


def test_source_version_follows_the_source_text():
    text = inspect.getsource(key_of)
    assert source_version(key_of) == source_version(text) and len(source_version(key_of)) == 16
    assert source_version(text.replace("hexdigest", "digest")) != source_version(key_of)  # an edit: another version
    assert source_version(key_of, key_hasher) != source_version(key_hasher, key_of)  # order matters: parts keep it
