"""Read a JUnit XML report with junitparser (the maintained Python JUnit
library, pinned in tests/python-requirements.txt) and print what it found as
JSON, for tests/loops/expect.rs:

    python tests/junit_read.py REPORT.xml

{"suites": [{"name", "tests", "failures", "errors", "system_err",
             "cases": [{"classname", "name", "result", "message"}]}]}
where result is "passed", "failure", "error" or "skipped".
"""

import json
import sys
import xml.etree.ElementTree as ET

from junitparser import Error, Failure, JUnitXml, Skipped


def result(case):
    for r in case.result:
        if isinstance(r, Failure):
            return "failure", r.message
        if isinstance(r, Error):
            return "error", r.message
        if isinstance(r, Skipped):
            return "skipped", r.message
    return "passed", None


def main():
    xml = JUnitXml.fromfile(sys.argv[1])
    # junitparser reads the cases; a suite's system-err, the standard library's parser.
    errs = [(e.findtext("system-err") or "") for e in ET.parse(sys.argv[1]).getroot().iter("testsuite")]
    suites = []
    for suite, err in zip(xml, errs):
        cases = []
        for case in suite:
            kind, message = result(case)
            cases.append({"classname": case.classname, "name": case.name, "result": kind, "message": message})
        suites.append({
            "name": suite.name,
            "tests": suite.tests,
            "failures": suite.failures,
            "errors": suite.errors,
            "system_err": err,
            "cases": cases,
        })
    json.dump({"suites": suites}, sys.stdout)


if __name__ == "__main__":
    main()
