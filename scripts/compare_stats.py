"""Compare two ensembles' statistics files (issue 6 validations): curves and d_c within errors.

    python scripts/compare_stats.py REFERENCE_stats.h5 OTHER_stats.h5
"""

import json
import sys

from shrinkwarp.analysis.compare import compare_stats

if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    print(json.dumps(compare_stats(sys.argv[1], sys.argv[2]), indent=1))
